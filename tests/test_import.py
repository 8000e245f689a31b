"""`hopplan import`: Astrobee bags and Motive/Vicon exports of a known motion come back as that motion.

The known motion is planar in the table frame: both body CoMs drift and turn at
constant rates, q4 ramps down until the release at 1 s. The test files carry it
the way the testbeds do: tracked frames away from the body CoM and turned
against the link axes (AB1 lies on its side, its joint axis along its body y),
AB2 tilted by a degree and sinking 2 mm, two robots on two clocks at different
rates, a Y-up motion-capture frame, millimetres, Euler angles.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.io.recording import read_recording

ROOT = Path(__file__).resolve().parents[1]
EPOCH = 1_700_000_000  # the bags' clock [s, Unix time]
RELEASE_S = 1.0125  # a setpoint time (TC), between pose samples
TILT2_DEG = 1.0
SINK2_M = 0.002
DURATION_S = 3.0

TRACKING = """
[tracking]
proximal_joint = "top_aft_arm_proximal_joint"
gripper_joint = "top_aft_gripper_left_proximal_joint"
joint_sign = -1
joint_offset_deg = 90.0

[tracking.ab1]            # Astrobee on its side: its body y axis is the joint axis
com_offset_m = [0.01, -0.02, 0.03]
link_x_axis = [1.0, 0.0, 0.0]
proximal_axis = [0.0, 1.0, 0.0]

[tracking.ab2]            # upright, the body link's x axis along the tracked frame's -y
com_offset_m = [-0.015, 0.0, 0.02]
link_x_axis = [0.0, -1.0, 0.0]
proximal_axis = [0.0, 0.0, 1.0]
"""


def truth(t: np.ndarray) -> dict[str, np.ndarray]:
    """The known motion (t from the start of AB1's record) in the recording's columns."""
    return {
        "ab1_x": 0.10 - 0.03 * t, "ab1_y": -0.02 * t, "ab1_theta": 0.2 + 0.15 * t,
        "ab2_x": 0.28 + 0.03 * t, "ab2_y": 0.49 + 0.02 * t, "ab2_theta": 1.5 - 0.08 * t,
        "q4": 1.2 - 0.6 * np.clip(t, 0.0, RELEASE_S) / RELEASE_S,
    }


def tracked(t: np.ndarray, vehicle: str) -> tuple[np.ndarray, Rotation]:
    """A vehicle's tracked frame (position, rotation) in the table frame (z up) at times t."""
    m = truth(t)
    if vehicle == "ab1":
        rot = Rotation.from_euler("z", m["ab1_theta"][:, None]) * Rotation.from_euler("x", 90, degrees=True)
        offset, z = np.array([0.01, -0.02, 0.03]), 0.0 * t
    else:
        rot = (Rotation.from_euler("z", (m["ab2_theta"] + math.pi / 2)[:, None])
               * Rotation.from_euler("y", TILT2_DEG, degrees=True))
        offset, z = np.array([-0.015, 0.0, 0.02]), -SINK2_M * t / DURATION_S
    com = np.column_stack([m[f"{vehicle}_x"], m[f"{vehicle}_y"], z])
    return com - rot.apply(offset), rot


@pytest.fixture(scope="module")
def problem_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("problem") / "ames_tracked.toml"
    path.write_text((ROOT / "problems/ames_irg_s3.toml").read_text() + TRACKING)
    return path


def run(*args: str):
    return CliRunner().invoke(build_app(), ["import", *map(str, args)])


# ----------------------------------------------------------------------------------------- bags


def write_bag(path: Path, topics: dict[str, list[tuple[float, object]]], types: dict[str, str]) -> Path:
    from rosbags.rosbag1 import Writer

    from hopplan.io.importers.rosbag import typestore

    store = typestore()
    with Writer(path) as writer:
        for topic, msgs in topics.items():
            conn = writer.add_connection(topic, types[topic], typestore=store)
            for t_s, msg in msgs:
                writer.write(conn, EPOCH * 10**9 + round(t_s * 1e9), store.serialize_ros1(msg, types[topic]))
    return path


def _header(store, t_s: float):
    """A header stamped t_s after EPOCH, in integer seconds and nanoseconds as ROS has them."""
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    ns = EPOCH * 10**9 + round(t_s * 1e9)
    return Header(seq=0, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="world")


def _pose(store, p, q):
    g = store.types
    return g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                       orientation=g["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2],
                                                                                   w=q[3]))


def pose_msgs(vehicle: str, t: np.ndarray, kind: str = "PoseStamped",
              shift_s: float = 0.0) -> list[tuple[float, object]]:
    from hopplan.io.importers.rosbag import typestore

    store = typestore()
    pos, rot = tracked(t, vehicle)
    quat = rot.as_quat()
    out = []
    for k, tk in enumerate(t):
        stamp = shift_s + tk
        if kind == "PoseStamped":
            msg = store.types["geometry_msgs/msg/PoseStamped"](header=_header(store, stamp),
                                                               pose=_pose(store, pos[k], quat[k]))
        else:
            v3 = store.types["geometry_msgs/msg/Vector3"]
            zero = v3(x=0.0, y=0.0, z=0.0)
            msg = store.types["ff_msgs/msg/EkfState"](
                header=_header(store, stamp), child_frame_id="body", pose=_pose(store, pos[k], quat[k]),
                velocity=zero, omega=zero, gyro_bias=zero, accel=zero, accel_bias=zero,
                cov_diag=np.zeros(15, np.float32), confidence=0, aug_state_enum=0, status=0, of_count=0,
                ml_count=0, hr_global_pose=_pose(store, (0, 0, 0), (0, 0, 0, 1)),
                ml_mahal_dists=np.zeros(50, np.float32), estimating_bias=False)
        out.append((stamp, msg))
    return out


def joint_msgs(t: np.ndarray, values: dict[str, np.ndarray]) -> list[tuple[float, object]]:
    from hopplan.io.importers.rosbag import typestore

    store = typestore()
    js = store.types["sensor_msgs/msg/JointState"]
    return [(tk, js(header=_header(store, tk), name=list(values),
                            position=np.array([v[k] for v in values.values()]), velocity=np.zeros(0),
                            effort=np.zeros(0))) for k, tk in enumerate(t)]


def raw_joint(q4: np.ndarray) -> np.ndarray:
    """The arm's own joint angle for q4 (tracking: q4 = -raw + 90 deg)."""
    return -(q4 - math.radians(90.0))


T1 = np.arange(0.0, DURATION_S + 1e-9, 0.02)  # AB1 localization, 50 Hz
T2 = np.arange(-0.5, DURATION_S - 0.4 + 1e-9, 0.025)  # AB2 localization, 40 Hz, starts earlier, ends earlier
TJ = np.arange(-0.2, DURATION_S + 1e-9, 0.01)  # joint telemetry, 100 Hz
TC = np.arange(-0.2, DURATION_S + 1e-9, 0.05) + 0.0125  # setpoints and gripper goals, 20 Hz
# Gripper goals: open, closed on the handrail before AB1's record starts, opened at the release.
GRIPPER = np.where((TC > -0.1) & (TC < RELEASE_S - 1e-9), 0.0, 100.0)
PS, JS, EKF = "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/JointState", "ff_msgs/msg/EkfState"


def ab1_topics(ns: str = "") -> tuple[dict, dict]:
    arm, grip = "top_aft_arm_proximal_joint", "top_aft_gripper_left_proximal_joint"
    topics = {
        f"{ns}/loc/pose": pose_msgs("ab1", T1),
        f"{ns}/joint_states": joint_msgs(TJ, {"top_aft_arm_distal_joint": 0 * TJ,
                                              arm: raw_joint(truth(TJ)["q4"])}),
        f"{ns}/joint_goals": joint_msgs(TC, {arm: raw_joint(truth(TC)["q4"]),
                                             grip: GRIPPER}),
    }
    return topics, {f"{ns}/loc/pose": PS, f"{ns}/joint_states": JS, f"{ns}/joint_goals": JS}


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bags")
    topics, types = ab1_topics()
    ab1 = write_bag(d / "bumble.bag", topics, types)
    ab2 = write_bag(d / "queen.bag", {"/gnc/ekf": pose_msgs("ab2", T2, kind="EkfState")}, {"/gnc/ekf": EKF})
    late = write_bag(d / "late.bag", {"/loc/pose": pose_msgs("ab2", T2, shift_s=100.0)},
                     {"/loc/pose": PS})
    bare = write_bag(d / "bare.bag", {"/joint_states": joint_msgs(TJ, {"x": 0 * TJ})}, {"/joint_states": JS})
    t1, ty1 = ab1_topics("/bumble")
    both = write_bag(d / "both.bag", {**t1, "/queen/loc/pose": pose_msgs("ab2", T2)},
                     {**ty1, "/queen/loc/pose": PS})
    return {"ab1": ab1, "ab2": ab2, "late": late, "bare": bare, "both": both}


def check_motion(out: Path, *, joint: bool) -> None:
    rec = read_recording(out)
    t = rec.t
    inside = T1[: np.searchsorted(T1, T2[-1], side="right")]  # AB1's samples, inside AB2's span
    np.testing.assert_allclose(t, inside, atol=1e-9)  # the stamps' nanoseconds survive
    want = truth(t)
    for col in ("ab1_x", "ab1_y", "ab2_x", "ab2_y"):
        np.testing.assert_allclose(rec.columns[col], want[col], atol=2e-6, err_msg=col)
    for col in ("ab1_theta", "ab2_theta"):
        np.testing.assert_allclose(rec.columns[col], want[col], atol=1e-6, err_msg=col)
    assert float(rec.meta["tilt_ab1_deg"]) == pytest.approx(0.0, abs=1e-5)
    assert float(rec.meta["tilt_ab2_deg"]) == pytest.approx(TILT2_DEG, abs=1e-5)
    assert float(rec.meta["out_of_plane_ab1_m"]) == pytest.approx(0.0, abs=1e-7)
    assert float(rec.meta["out_of_plane_ab2_m"]) == pytest.approx(SINK2_M * t[-1] / DURATION_S, abs=1e-6)
    if joint:
        np.testing.assert_allclose(rec.columns["q4"], want["q4"], atol=1e-6)
        # A setpoint holds until the next one is sent (20 Hz).
        last_sent = TC[np.searchsorted(TC, t, side="right") - 1]
        np.testing.assert_allclose(rec.columns["q4_cmd"], truth(last_sent)["q4"], atol=1e-6)
        assert rec.release_time_s == pytest.approx(RELEASE_S, abs=1e-6)
        assert math.radians(float(rec.meta["start_angle_deg"])) == pytest.approx(1.2, abs=1e-5)
        assert math.radians(float(rec.meta["release_angle_deg"])) == pytest.approx(0.6, abs=1e-5)


def test_two_bags_round_trip(bags, problem_file, tmp_path) -> None:
    out = tmp_path / "run.csv"
    result = run(bags["ab1"], bags["ab2"], "--problem", problem_file, "--out", out)
    assert result.exit_code == 0, result.output
    assert "release at 1.012500 s" in result.output
    check_motion(out, joint=True)
    rec = read_recording(out)
    assert rec.meta["problem"] == "ames_irg_s3"
    assert rec.meta["pose_topics"] == "AB1 /loc/pose, AB2 /gnc/ekf"
    assert float(rec.meta["time_origin_s"]) == pytest.approx(EPOCH, abs=1e-6)


def test_one_bag_with_robot_namespaces(bags, problem_file, tmp_path) -> None:
    out = tmp_path / "run.csv"
    result = run(bags["both"], "--problem", problem_file, "--out", out, "--ab1", "bumble", "--ab2", "queen")
    assert result.exit_code == 0, result.output
    check_motion(out, joint=True)


@pytest.mark.parametrize(("sources", "extra", "message"), [
    (("ab1", "bare"), (), "bare.bag: no AB2 localization (/loc/truth/pose or /loc/pose or /gnc/ekf) topic; "
                          "the bag has: /joint_states"),
    (("ab1", "late"), (), "the clocks do not overlap"),
    (("ab1",), (), "1 bag(s) given: give two bags"),
    (("ab1", "ab2"), ("--pose-topic", "/loc/truth/pose"), "no AB1 localization (/loc/truth/pose)"),
    (("both",), ("--ab1", "bumble", "--ab2", "honey"), "no bag has AB2's localization"),
])
def test_bad_bags_exit_2_naming_what_is_missing(bags, problem_file, tmp_path, sources, extra, message) -> None:
    out = tmp_path / "run.csv"
    result = run(*(bags[s] for s in sources), "--problem", problem_file, "--out", out, *extra)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output
    assert not out.exists()


def test_joint_missing_from_joint_states_is_named(bags, tmp_path) -> None:
    problem = tmp_path / "p.toml"
    problem.write_text((ROOT / "problems/ames_irg_s3.toml").read_text()
                       + TRACKING.replace('"top_aft_arm_proximal_joint"', '"shoulder"'))
    result = run(bags["ab1"], bags["ab2"], "--problem", problem, "--out", tmp_path / "r.csv")
    assert result.exit_code == 2
    assert "joint 'shoulder' (tracking.proximal_joint" in result.output


# ------------------------------------------------------------------------------- motion capture

TM = np.arange(0.0, DURATION_S + 1e-9, 1 / 120)  # one mocap clock, 120 Hz
Y_UP = Rotation.from_matrix([[1, 0, 0], [0, 0, 1], [0, -1, 0]])  # table (z up) -> Motive (y up)
DROPPED = 7  # AB2 occluded in this frame


def motive_file(path: Path, *, euler: bool, mm: bool) -> Path:
    scale = 1000.0 if mm else 1.0
    info = ["Format Version", "1.23", "Take Name", "hop 3", "Capture Frame Rate", "120.000000",
            "Export Frame Rate", "120.000000", "Rotation Type", "XYZ" if euler else "Quaternion",
            "Length Units", "Millimeters" if mm else "Meters", "Coordinate Space", "Global"]
    types, names, ids, kinds, axes = [""], [""], [""], ["", ""], ["Frame", "Time (Seconds)"]
    types.append("Type"), names.append("Name"), ids.append("ID")
    cols = []
    for k, (vehicle, body) in enumerate((("ab2", "Queen"), ("ab1", "Bumble"))):  # AB2 first in the file
        pos, rot = tracked(TM, vehicle)
        pos, rot = Y_UP.apply(pos) * scale, Y_UP * rot
        r = rot.as_euler("XYZ", degrees=True) if euler else rot.as_quat()
        rl = ["X", "Y", "Z"] if euler else ["X", "Y", "Z", "W"]
        data = np.column_stack([r, pos, np.full(len(TM), 0.0001)])
        if vehicle == "ab2":
            data[DROPPED, :] = np.nan
        labels = [("Rotation", a) for a in rl] + [("Position", a) for a in "XYZ"] + [("Mean Marker Error", "")]
        for kind, axis in labels:
            types.append("Rigid Body"), names.append(body), ids.append(str(k + 1))
            kinds.append(kind), axes.append(axis)
        cols.append(data)
        # A marker of the rigid body: ignored.
        types += ["Rigid Body Marker"] * 3
        names += [f"{body}:Marker1"] * 3
        ids += ["x"] * 3
        kinds += ["Position"] * 3
        axes += ["X", "Y", "Z"]
        cols.append(np.zeros((len(TM), 3)))
    data = np.column_stack([np.arange(len(TM)), TM, *cols])
    lines = [",".join(info), "", ",".join(types), ",".join(names), ",".join(ids), ",".join(kinds),
             ",".join(axes)]
    lines += [",".join("" if not np.isfinite(x) else f"{x:.10g}" for x in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


def vicon_file(path: Path, *, rotation: str, sep: str = ",") -> Path:
    """A Vicon Tracker Objects export; `rotation` 'quaternion', 'euler' (XYZ) or 'helical' (the rotation
    vector); `sep` ';' writes a semicolon locale's export (decimal commas)."""
    rate = 120.0
    quat = rotation == "quaternion"
    names, axes, units, cols = ["", ""], ["Frame", "Sub Frame"], ["", ""], []
    for vehicle, body in (("ab1", "Bumble"), ("ab2", "Queen")):
        pos, rot = tracked(TM, vehicle)
        r = {"quaternion": rot.as_quat, "euler": lambda rot=rot: rot.as_euler("XYZ", degrees=True),
             "helical": lambda rot=rot: rot.as_rotvec(degrees=True)}[rotation]()
        rl = ["RX", "RY", "RZ", "RW"] if quat else ["RX", "RY", "RZ"]
        names += [f"Global Angle {body}:{body}"] + [""] * (len(rl) + 2)
        axes += [*rl, "TX", "TY", "TZ"]
        units += ["" if quat else "deg"] * len(rl) + ["mm"] * 3
        data = np.column_stack([r, pos * 1000.0])
        if vehicle == "ab2":
            data[DROPPED, :] = np.nan
        cols.append(data)
    data = np.column_stack([np.arange(len(TM)) + 1, np.zeros(len(TM)), *cols])

    def cell(x: float) -> str:
        return "" if not np.isfinite(x) else f"{x:.10g}".replace(".", "," if sep == ";" else ".")

    lines = ["Objects", f"{rate:g}", sep.join(names), sep.join(axes), sep.join(units)]
    lines += [sep.join(cell(x) for x in row) for row in data]
    lines += ["", "Trajectories", "120", sep.join(["ignored", "section"])]
    path.write_text("\n".join(lines) + "\n")
    return path


MOCAP = {
    "motive-quaternion-m": lambda p: motive_file(p, euler=False, mm=False),
    "motive-euler-mm": lambda p: motive_file(p, euler=True, mm=True),
    "vicon-euler-mm": lambda p: vicon_file(p, rotation="euler"),
    "vicon-quaternion-mm": lambda p: vicon_file(p, rotation="quaternion"),
    "vicon-helical-mm": lambda p: vicon_file(p, rotation="helical"),
    "vicon-helical-semicolons": lambda p: vicon_file(p, rotation="helical", sep=";"),
}


@pytest.mark.parametrize("kind", MOCAP)
def test_mocap_round_trip(kind, problem_file, tmp_path) -> None:
    src, out = MOCAP[kind](tmp_path / f"{kind}.csv"), tmp_path / "run.csv"
    result = run(src, "--problem", problem_file, "--out", out, "--ab1", "Bumble", "--ab2", "Queen",
                 "--start-angle", "68.75", "--release-angle", "34.4", "--release-time", "1.0")
    assert result.exit_code == 0, result.output
    rec = read_recording(out)
    t = rec.t
    np.testing.assert_allclose(t, TM - TM[0], atol=1e-9)
    want = truth(t)
    ok = np.arange(len(t)) != DROPPED
    assert np.isnan(rec.columns["ab2_x"][DROPPED]) and np.isfinite(rec.columns["ab1_x"][DROPPED])
    assert rec.meta["dropped_samples_ab2"] == "1" and rec.meta["dropped_samples_ab1"] == "0"
    for col in ("ab1_x", "ab1_y", "ab1_theta", "ab2_x", "ab2_y", "ab2_theta"):
        np.testing.assert_allclose(rec.columns[col][ok], want[col][ok], atol=1e-6, err_msg=col)
    assert float(rec.meta["tilt_ab2_deg"]) == pytest.approx(TILT2_DEG, abs=1e-4)
    assert float(rec.meta["out_of_plane_ab2_m"]) == pytest.approx(SINK2_M, abs=1e-6)
    assert "q4" not in rec.columns
    assert rec.release_time_s == 1.0
    assert float(rec.meta["start_angle_deg"]) == 68.75
    if kind.startswith("vicon-helical"):
        assert rec.meta["rotation"].startswith("helical (the reading whose bodies turn about one axis")
    if kind == "vicon-euler-mm":
        assert rec.meta["rotation"].startswith("Euler XYZ")


@pytest.mark.parametrize(("content", "args", "message"), [
    ("hello,world\n1,2\n", ("--ab1", "A", "--ab2", "B"), "unknown layout"),
    (None, ("--ab1", "Bumble", "--ab2", "Honey", "--start-angle", "1", "--release-angle", "0"),
     "no rigid body named 'Honey' for AB2 (rigid bodies in the file: Queen, Bumble)"),
    (None, ("--ab1", "Bumble", "--ab2", "Queen"), "start_angle_deg: the data have no q4"),
    (None, ("--ab1", "Bumble", "--ab2", "Queen", "--start-angle", "1"), "give --release-angle [deg] (and "
                                                                         "--release-time [s])"),
    (None, (), "name the rigid bodies: --ab1 NAME --ab2 NAME"),
])
def test_bad_mocap_exit_2_naming_what_is_missing(problem_file, tmp_path, content, args, message) -> None:
    src = tmp_path / "take.csv"
    if content is None:
        motive_file(src, euler=False, mm=False)
    else:
        src.write_text(content)
    out = tmp_path / "run.csv"
    result = run(src, "--problem", problem_file, "--out", out, *args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not out.exists()


def test_vicon_object_missing_is_named(problem_file, tmp_path) -> None:
    src = vicon_file(tmp_path / "take.csv", rotation="euler")
    result = run(src, "--problem", problem_file, "--out", tmp_path / "r.csv", "--ab1", "Bumble", "--ab2", "FSS2",
                 "--start-angle", "1", "--release-angle", "0")
    assert result.exit_code == 2
    assert "no object named 'FSS2' for AB2 (objects in the file: Bumble, Queen)" in result.output


def test_missing_source_file(problem_file, tmp_path) -> None:
    result = run(tmp_path / "none.bag", "--problem", problem_file, "--out", tmp_path / "r.csv")
    assert result.exit_code == 2
    assert "none.bag: no such file" in result.output


def test_bad_tracking_table_is_named(tmp_path) -> None:
    problem = tmp_path / "p.toml"
    problem.write_text((ROOT / "problems/ames_irg_s3.toml").read_text()
                       + TRACKING.replace("link_x_axis = [1.0, 0.0, 0.0]", "link_x_axis = [0.0, 2.0, 0.0]"))
    src = tmp_path / "take.csv"
    motive_file(src, euler=False, mm=False)
    result = run(src, "--problem", problem, "--out", tmp_path / "r.csv", "--ab1", "Bumble", "--ab2", "Queen")
    assert result.exit_code == 2
    assert "p.toml: tracking.ab1: link_x_axis must lie across proximal_axis" in result.output


# ------------------------------------------------------------------------------- hostile input (issue 12)


def test_bags_without_topics_say_so(problem_file, tmp_path) -> None:
    empty = write_bag(tmp_path / "nothing.bag", {}, {})
    result = run(empty, "--problem", problem_file, "--out", tmp_path / "r.csv", "--ab1", "bumble", "--ab2", "queen")
    assert result.exit_code == 2, result.output
    assert result.stderr.strip().endswith("topics: none")


def semicolon_locale(text: str) -> str:
    """The export as a locale with decimal commas writes it: ';' between cells, ',' before decimals."""
    return text.replace(",", ";").replace(".", ",")


@pytest.mark.parametrize("kind", ["motive-quaternion-m", "motive-euler-mm"])  # Vicon's: MOCAP above
def test_a_semicolon_separated_motive_export_reads_as_the_comma_one(kind, problem_file, tmp_path) -> None:
    src = MOCAP[kind](tmp_path / "take.csv")
    local = tmp_path / "take_semicolon.csv"
    local.write_text(semicolon_locale(src.read_text()))
    args = ("--problem", problem_file, "--ab1", "Bumble", "--ab2", "Queen", "--start-angle", "68.75",
            "--release-angle", "34.4", "--release-time", "1.0")
    for path, out in ((src, tmp_path / "a.csv"), (local, tmp_path / "b.csv")):
        result = run(path, "--out", out, *args)
        assert result.exit_code == 0, result.output
    a, b = read_recording(tmp_path / "a.csv"), read_recording(tmp_path / "b.csv")
    assert set(a.columns) == set(b.columns)
    for col in a.columns:
        np.testing.assert_array_equal(a.columns[col], b.columns[col], err_msg=col)
