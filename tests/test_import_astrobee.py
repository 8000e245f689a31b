"""`hopplan import` of Astrobee bags as the robots write them, without a [tracking] table.

A nominal hop from hopplan's simulator (synth: mocap noise, a quantised encoder) is
written as two Astrobees record it: each robot its own "immediate" and "delayed" bag,
Unix-time stamps on each robot's own clock (AB2's 50 ms ahead), the localization pose in
the body frame (AB1 on its side, AB2 upright; the granite world's z down), the pose stream
starting 7 ms before the joint's, /joint_states with all six arm joints, the setpoints
streamed on /joint_goals from the toss start only, the arm behaviour's gripper goal
`top_aft_gripper_joint` sent once at the release, and a topic whose message definition is
missing. The import must give back the simulator's recording, one that `hopplan diagnose`
finds nominal.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import read_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import assert_nominal, diagnosed, run

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems/ames_irg_s3.toml"
EPOCH = 1_700_000_000  # Unix time [s] of the synthetic run's t = 0
AB2_CLOCK_S = 0.050  # AB2's clock runs this far ahead of AB1's
POSE_LEAD_S = 0.007  # AB1's pose stream starts this long before its joint stream
WORLD_HEIGHT_M = -0.7  # both bodies' height along the table normal in the (z down) world frame
ARM = ("top_aft_arm_proximal_joint", "top_aft_arm_distal_joint", "top_aft_gripper_left_proximal_joint",
       "top_aft_gripper_left_distal_joint", "top_aft_gripper_right_proximal_joint",
       "top_aft_gripper_right_distal_joint")
PS, JS = "geometry_msgs/msg/PoseStamped", "sensor_msgs/msg/JointState"


@pytest.fixture(scope="module")
def hop() -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """A nominal synthetic recording of the Ames set-up (AB1 tosses off AB2)."""
    return synthesize(HopModel(load_problem(PROBLEM)), [], seed=7, duration_s=3.0)


# The table frame of the recording in the granite world (z down): AB1's joint axis (body -y)
# points up, so the planar x is world x and the planar y is world -y (docs/physics.md: z up).
E1, E2, N = np.array([1.0, 0.0, 0.0]), np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, -1.0])


def _in_world(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return x[:, None] * E1 + y[:, None] * E2 + WORLD_HEIGHT_M * N


def body_poses(cols: dict[str, np.ndarray], vehicle: str) -> tuple[np.ndarray, np.ndarray]:
    """The Astrobee body frame's position and quaternion (x y z w) in the world for a recording's
    planar body pose: AB1 on its side (body -z along L1's x axis, body -y up), AB2 upright (body +x
    along L4's x axis, body z down)."""
    th = cols[f"{vehicle}_theta"]
    d = np.cos(th)[:, None] * E1 + np.sin(th)[:, None] * E2
    if vehicle == "ab1":
        bz, by = -d, np.broadcast_to(-N, d.shape)
        bx = np.cross(by, bz)
    else:
        bx, bz = d, np.broadcast_to(-N, d.shape)
        by = np.cross(bz, bx)
    rot = Rotation.from_matrix(np.stack([bx, by, bz], axis=2))
    return _in_world(cols[f"{vehicle}_x"], cols[f"{vehicle}_y"]), rot.as_quat()


def _store():
    from hopplan.io.importers.rosbag import typestore

    return typestore()


def _header(t_s: float):
    g = _store().types
    ns = EPOCH * 10**9 + round(t_s * 1e9)
    return g["std_msgs/msg/Header"](seq=0, stamp=g["builtin_interfaces/msg/Time"](sec=ns // 10**9,
                                                                                 nanosec=ns % 10**9),
                                    frame_id="world")


def pose_msgs(t: np.ndarray, pos: np.ndarray, quat: np.ndarray) -> list[tuple[float, object]]:
    g = _store().types
    out = []
    for tk, p, q in zip(t, pos, quat, strict=True):
        pose = g["geometry_msgs/msg/Pose"](position=g["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
                                           orientation=g["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2],
                                                                                       w=q[3]))
        out.append((tk, g[PS](header=_header(tk), pose=pose)))
    return out


def joint_msgs(t: np.ndarray, names: tuple[str, ...], values: np.ndarray) -> list[tuple[float, object]]:
    js = _store().types[JS]
    values = np.asarray(values, dtype=float).reshape(len(t), len(names))
    return [(tk, js(header=_header(tk), name=list(names), position=values[k], velocity=np.zeros(len(names)),
                    effort=np.zeros(len(names)))) for k, tk in enumerate(t)]


def write_bag(path: Path, topics: dict[str, tuple[str, list]], *, undefined: str | None = None) -> Path:
    """A ROS1 bag of `topics` (name: (type, [(t, message)])), stamped and recorded at EPOCH + t; with
    `undefined`, one more topic whose connection carries no message definition."""
    from rosbags.rosbag1 import Writer

    store = _store()
    with Writer(path) as writer:
        for topic, (msgtype, msgs) in topics.items():
            conn = writer.add_connection(topic, msgtype, typestore=store)
            for t_s, msg in msgs:
                writer.write(conn, EPOCH * 10**9 + round(t_s * 1e9), store.serialize_ros1(msg, msgtype))
        if undefined:
            conn = writer.add_connection(undefined, "ff_msgs/msg/FlightMode", msgdef="",
                                         md5sum="0123456789abcdef0123456789abcdef")
            for k in range(5):
                writer.write(conn, EPOCH * 10**9 + k * 10**8, b"\x01\x02\x03")
    return path


def astrobee_bags(folder: Path, cols: dict[str, np.ndarray], meta: dict[str, object], *,
                  ab2_clock_s: float = AB2_CLOCK_S, gripper_goal: bool = True,
                  one_goal: bool = False) -> dict[str, Path]:
    """The hop as two Astrobees record it (see the module docstring); without `gripper_goal`, the
    gripper's opening is only in its telemetry; with `one_goal`, the arm is sent one goal (the
    command's last value) at the toss start instead of the streamed setpoints."""
    t = cols["t"]
    release = float(meta["release_time"])
    pos1, q1 = body_poses(cols, "ab1")
    pos2, q2 = body_poses(cols, "ab2")
    t_pose1 = np.concatenate([[t[0] - POSE_LEAD_S], t])  # one more still sample before the joint's first
    pos1, q1 = np.vstack([pos1[:1], pos1]), np.vstack([q1[:1], q1])
    # The gripper (URDF left proximal joint, rad) closed on the handrail, opening 50 ms after its goal.
    grip = np.interp(t, [release + 0.05, release + 0.35], [0.349066, 0.698132])
    arm = np.column_stack([cols["q4"], 0 * t, grip, -1.0 + 0 * t, -grip, 1.0 + 0 * t])
    toss = t >= 1.0 - 1e-9  # synth's rest segment is 1 s; the setpoint stream starts with the toss
    goals = (joint_msgs(t[toss][:1], ARM[:1], cols["q4_cmd"][-1:]) if one_goal else
             joint_msgs(t[toss], ARM[:1], cols["q4_cmd"][toss]))
    if gripper_goal:
        goals += joint_msgs(np.array([release]), ("top_aft_gripper_joint",), [0.0])  # open: 100 % - 100
    goals.sort(key=lambda m: m[0])
    held = np.round(0.02 / math.radians(0.088)) * math.radians(0.088)  # AB2's proximal joint, held
    ab2_arm = np.column_stack([held + 0 * t, 0 * t, 0.349066 + 0 * t, -1.0 + 0 * t, -0.349066 + 0 * t,
                               1.0 + 0 * t])
    t2 = t + ab2_clock_s
    return {
        "ab1_immediate": write_bag(folder / "bumble_immediate.bag", {
            "/loc/pose": (PS, pose_msgs(t_pose1, pos1, q1)), "/joint_goals": (JS, goals)}),
        "ab1_delayed": write_bag(folder / "bumble_delayed.bag", {"/joint_states": (JS, joint_msgs(t, ARM, arm))},
                                 undefined="/mob/flight_mode"),
        "ab2_immediate": write_bag(folder / "queen_immediate.bag", {"/loc/pose": (PS, pose_msgs(t2, pos2, q2))}),
        "ab2_delayed": write_bag(folder / "queen_delayed.bag", {"/joint_states": (JS, joint_msgs(t2, ARM, ab2_arm))},
                                 undefined="/hw/pmc/telemetry"),
    }


@pytest.fixture(scope="module")
def bags(tmp_path_factory, hop) -> dict[str, Path]:
    return astrobee_bags(tmp_path_factory.mktemp("astrobee"), *hop)


def _import(sources: list[Path], out: Path, *extra: object):
    return run("import", *sources, "--problem", PROBLEM, "--out", out, *extra)


@pytest.fixture(scope="module")
def imported(bags, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("imported") / "run.csv"
    result = _import([bags["ab1_immediate"], bags["ab1_delayed"], bags["ab2_immediate"], bags["ab2_delayed"]], out)
    assert result.exit_code == 0, result.output
    return out, result.output


def test_astrobee_bags_give_back_the_recording(imported, hop) -> None:
    out, _ = imported
    cols, meta = hop
    rec = read_recording(out)
    n = rec.t.size  # AB2's track, its clock offset taken out, may end a sample or two early
    assert n >= cols["t"].size - 2
    np.testing.assert_allclose(rec.t, cols["t"][:n], atol=1e-9)  # starts with the joint telemetry, not 7 ms before
    for c in ("ab1_x", "ab1_y", "ab1_theta", "q4", "q4_cmd"):
        np.testing.assert_allclose(rec.columns[c], cols[c][:n], atol=2e-6, err_msg=c)
    # AB2 is interpolated across its clock offset's estimate: within its noise (0.5 mm, 0.003 rad).
    for c, tol in (("ab2_x", 1.5e-3), ("ab2_y", 1.5e-3), ("ab2_theta", 8e-3)):
        assert np.max(np.abs(rec.columns[c] - cols[c][:n])) < tol, c
    assert float(rec.meta["start_angle_deg"]) == pytest.approx(-20.0, abs=1e-6)
    assert float(rec.meta["release_angle_deg"]) == pytest.approx(0.0, abs=0.5)
    assert rec.release_time_s == pytest.approx(float(meta["release_time"]), abs=1e-6)
    assert float(rec.meta["tilt_ab1_deg"]) < 1e-4 and float(rec.meta["tilt_ab2_deg"]) < 1e-4
    assert "first setpoint" in rec.meta["q4_cmd_rest"]
    assert "Astrobee body frame" in rec.meta["tracking_ab1"]


def test_the_clock_offset_is_estimated_and_reported(imported) -> None:
    out, output = imported
    offset = float(read_recording(out).meta["clock_offset_ab2_s"].split()[0])
    assert offset == pytest.approx(AB2_CLOCK_S, abs=0.003)
    assert "AB2's clock is +5" in output and "ms off AB1's (from the rigid stack before the release)" in output


def test_the_summary_says_what_was_read(imported) -> None:
    _, output = imported
    assert "streams: AB1 /loc/pose 100 Hz, AB2 /loc/pose 100 Hz, q4 100 Hz, q4_cmd 100 Hz" in output
    assert "release at" in output and "(the gripper's open goal (top_aft_gripper_joint on /joint_goals" in output
    assert "joint: q4 -20.0 to" in output and "(limits -120 to 90 deg)" in output
    assert re.search(r"starts \d ms after the poses, where the joint telemetry does", output)
    assert "AB1's bags: " in output and "bumble_immediate.bag" in output


def test_the_import_diagnoses_as_nominal(imported, tmp_path) -> None:
    out, _ = imported
    assert_nominal(diagnosed(out, PROBLEM, tmp_path)[0])


def test_bags_given_in_the_wrong_order_are_swapped(bags, tmp_path) -> None:
    out = tmp_path / "run.csv"
    result = _import([bags["ab2_immediate"], bags["ab2_delayed"], bags["ab1_immediate"], bags["ab1_delayed"]], out)
    assert result.exit_code == 0, result.output
    assert "bags given AB2's first: the proximal joint moves" in result.output
    assert float(read_recording(out).meta["start_angle_deg"]) == pytest.approx(-20.0, abs=1e-6)


def test_interleaved_bag_sets_are_refused(bags, tmp_path) -> None:
    out = tmp_path / "run.csv"
    result = _import([bags["ab1_immediate"], bags["ab2_immediate"], bags["ab1_delayed"], bags["ab2_delayed"]], out)
    assert result.exit_code == 2, result.output
    assert "give each robot's bags together, AB1's first" in result.output
    assert not out.exists()


def test_truth_pose_is_used_when_the_bag_has_it(hop, tmp_path) -> None:
    cols, meta = hop
    t = cols["t"]
    pos1, q1 = body_poses(cols, "ab1")
    off = pos1 + np.array([0.3, 0.0, 0.0])  # /loc/pose 30 cm off the truth
    b = astrobee_bags(tmp_path, cols, meta, ab2_clock_s=0.0)
    truth = write_bag(tmp_path / "bumble_truth.bag", {"/loc/truth/pose": (PS, pose_msgs(t, pos1, q1))})
    wrong = write_bag(tmp_path / "bumble_wrong.bag", {"/loc/pose": (PS, pose_msgs(t, off, q1)),
                                                       "/joint_states": (JS, joint_msgs(t, ARM[:1], cols["q4"]))})
    out = tmp_path / "run.csv"
    result = _import([truth, wrong, b["ab2_immediate"]], out, "--release-angle", "0", "--release-time", "2.1")
    assert result.exit_code == 0, result.output
    rec = read_recording(out)
    assert rec.meta["pose_topics"] == "AB1 /loc/truth/pose, AB2 /loc/pose"
    np.testing.assert_allclose(rec.columns["ab1_x"], cols["ab1_x"][:rec.t.size], atol=2e-6)


def test_namespaces_given_the_wrong_way_round_are_refused(hop, tmp_path) -> None:
    cols, _ = hop
    t = cols["t"]
    pos1, q1 = body_poses(cols, "ab1")
    pos2, q2 = body_poses(cols, "ab2")
    both = write_bag(tmp_path / "both.bag", {
        "/bumble/loc/pose": (PS, pose_msgs(t, pos1, q1)), "/queen/loc/pose": (PS, pose_msgs(t, pos2, q2)),
        "/bumble/joint_states": (JS, joint_msgs(t, ARM[:1], cols["q4"])),
        "/queen/joint_states": (JS, joint_msgs(t, ARM[:1], 0 * t))})
    result = _import([both], tmp_path / "r.csv", "--ab1", "queen", "--ab2", "bumble", "--release-angle", "0",
                     "--release-time", "2.1")
    assert result.exit_code == 2, result.output
    assert "--ab1 queen: its proximal joint spans 0.0 deg while --ab2 bumble's spans" in result.output
    assert "swap --ab1 and --ab2" in result.output


def test_an_empty_pose_topic_falls_back_or_is_named(hop, tmp_path) -> None:
    cols, meta = hop
    t = cols["t"]
    pos1, q1 = body_poses(cols, "ab1")
    b = astrobee_bags(tmp_path, cols, meta, ab2_clock_s=0.0)
    empty = write_bag(tmp_path / "empty.bag", {"/loc/pose": (PS, []), "/joint_states": (JS, joint_msgs(t, ARM[:1],
                                                                                                       cols["q4"]))})
    result = _import([empty, b["ab2_immediate"]], tmp_path / "r.csv")
    assert result.exit_code == 2, result.output
    assert "empty.bag: /loc/pose has no messages (AB1's localization)" in result.output
    assert "Traceback" not in result.output
    ekf_too = write_bag(tmp_path / "ekf.bag", {"/loc/pose": (PS, []), "/gnc/ekf": (PS, pose_msgs(t, pos1, q1)),
                                               "/joint_states": (JS, joint_msgs(t, ARM[:1], cols["q4"]))})
    result = _import([ekf_too, b["ab2_immediate"]], tmp_path / "r.csv", "--release-angle", "0")
    assert result.exit_code == 0, result.output
    assert read_recording(tmp_path / "r.csv").meta["pose_topics"] == "AB1 /gnc/ekf, AB2 /loc/pose"


@pytest.mark.parametrize(("table", "message"), [
    ("[tracking]\njoint_sign = -1\njoint_offset_deg = 180.0\n",
     "q4 spans 177.8 to 200.0 deg, outside the q4 joint limits"),
    ("[tracking.ab2]\nproximal_axis = [1.0, 0.0, 0.0]\nlink_x_axis = [0.0, 1.0, 0.0]\n",
     "AB2's joint axis is 90 deg from the plane of AB1's joint"),
])
def test_implausible_imports_are_refused(bags, tmp_path, table, message) -> None:
    problem = tmp_path / "ames_irg_s3.toml"
    problem.write_text(PROBLEM.read_text() + "\n" + table)
    out = tmp_path / "run.csv"
    result = run("import", bags["ab1_immediate"], bags["ab1_delayed"], bags["ab2_immediate"], bags["ab2_delayed"],
                 "--problem", problem, "--out", out)
    assert result.exit_code == 2, result.output
    assert message in result.output, result.output
    assert not out.exists()


def test_without_a_gripper_goal_the_release_is_where_the_gripper_opens(hop, tmp_path) -> None:
    cols, meta = hop
    b = astrobee_bags(tmp_path, cols, meta, ab2_clock_s=0.0, gripper_goal=False)
    out = tmp_path / "run.csv"
    result = _import([b["ab1_immediate"], b["ab1_delayed"], b["ab2_immediate"], b["ab2_delayed"]], out)
    assert result.exit_code == 0, result.output
    rec = read_recording(out)
    # The telemetry (100 Hz) starts to open 50 ms after the command: the release comes that late.
    assert rec.release_time_s == pytest.approx(float(meta["release_time"]) + 0.05, abs=0.011)
    assert "the gripper's telemetry starts to open (late by its reaction)" in rec.meta["release_source"]


def test_a_split_bag_is_merged(hop, tmp_path) -> None:
    """AB1's immediate bag split in two at 2 s (rosbag record --split): the same recording."""
    from rosbags.rosbag1 import Reader

    cols, meta = hop
    b = astrobee_bags(tmp_path, cols, meta)
    parts: list[dict[str, tuple[str, list]]] = [{}, {}]
    with Reader(b["ab1_immediate"]) as reader:
        for conn in reader.connections:
            for _, stamp, raw in reader.messages(connections=[conn]):
                msg = _store().deserialize_ros1(raw, conn.msgtype)
                part = parts[int(stamp >= (EPOCH + 2) * 10**9)]
                part.setdefault(conn.topic, (conn.msgtype, []))[1].append(((stamp - EPOCH * 10**9) * 1e-9, msg))
    split = [write_bag(tmp_path / f"bumble_immediate_{k}.bag", part) for k, part in enumerate(parts)]
    whole, pieces = tmp_path / "whole.csv", tmp_path / "pieces.csv"
    rest = [b["ab1_delayed"], b["ab2_immediate"], b["ab2_delayed"]]
    assert _import([b["ab1_immediate"], *rest], whole).exit_code == 0
    result = _import([*split, *rest], pieces)
    assert result.exit_code == 0, result.output
    assert "bumble_immediate_0.bag, " in result.output and "bumble_immediate_1.bag" in result.output
    a, c = read_recording(whole), read_recording(pieces)
    for col in a.columns:
        np.testing.assert_array_equal(a.columns[col], c.columns[col], err_msg=col)


@pytest.mark.parametrize("offset_s", [-0.35, 0.05, 0.35])
def test_clock_offsets_are_found_from_the_rigid_stack(hop, offset_s) -> None:
    from hopplan.io.importers.clocks import clock_offset

    cols, meta = hop
    t = cols["t"]
    p1 = np.vstack([t, cols["ab1_x"], cols["ab1_y"], cols["ab1_theta"]])
    p2 = np.vstack([t + offset_s, cols["ab2_x"], cols["ab2_y"], cols["ab2_theta"]])
    found = clock_offset(p1, p2, t, cols["q4"], float(meta["release_time"]))
    assert found.chi2 < 2.0
    assert found.se_s < 0.01
    assert found.offset_s == pytest.approx(offset_s, abs=max(4 * found.se_s, 0.005))


def test_before_a_single_goal_the_command_is_the_joint_at_rest(hop, tmp_path) -> None:
    cols, meta = hop
    b = astrobee_bags(tmp_path, cols, meta, ab2_clock_s=0.0, one_goal=True)
    out = tmp_path / "run.csv"
    result = _import([b["ab1_immediate"], b["ab1_delayed"], b["ab2_immediate"], b["ab2_delayed"]], out)
    assert result.exit_code == 0, result.output
    rec = read_recording(out)
    rest = rec.t < 1.0 - 1e-9
    assert np.all(rec.columns["q4_cmd"][rest] == pytest.approx(float(np.median(cols["q4"][cols["t"] < 1.0 - 1e-9])),
                                                             abs=1e-9))
    assert np.all(rec.columns["q4_cmd"][~rest] == pytest.approx(cols["q4_cmd"][-1], abs=1e-9))
    assert "the joint at rest (the first setpoint is away from it)" in rec.meta["q4_cmd_rest"]
