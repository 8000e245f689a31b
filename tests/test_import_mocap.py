"""`hopplan import` of a Motive export in its default Y-up frame, without a [tracking] table.

A nominal hop from hopplan's simulator is written as OptiTrack Motive exports it: Y up,
metres, quaternions, 100 Hz, each vehicle a rigid body defined level (its local y up, its
pivot at the body CoM, its local x along the body link). The import must find the table's
up axis from the motion, give back the simulator's planar poses, reconstruct q4 from the
bodies' headings up to the release (what a mocap-only lab has), and diagnose as nominal both
so and with the joint columns a lab adds from its arm's own log.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import assert_nominal, diagnosed, run

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems/ames_irg_s3.toml"
Y_UP = Rotation.from_matrix([[1, 0, 0], [0, 0, 1], [0, -1, 0]])  # table (z up) -> Motive (y up)
HEIGHT_M = 0.25  # the bodies' CoM above Motive's origin


@pytest.fixture(scope="module")
def hop() -> tuple[dict[str, np.ndarray], dict[str, object]]:
    return synthesize(HopModel(load_problem(PROBLEM)), [], seed=11, duration_s=3.0)


def motive_export(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """The hop as a Motive CSV export (1.23, quaternions, metres, Y up)."""
    t = cols["t"]
    info = ["Format Version", "1.23", "Take Name", "hop", "Capture Frame Rate", "100.000000",
            "Export Frame Rate", "100.000000", "Rotation Type", "Quaternion", "Length Units", "Meters",
            "Coordinate Space", "Global"]
    types, names, ids, kinds, axes = ["", "Type"], ["", "Name"], ["", "ID"], ["", ""], ["Frame", "Time (Seconds)"]
    data = [np.arange(t.size), t]
    for k, (vehicle, body) in enumerate((("ab1", "Bumble"), ("ab2", "Queen"))):
        table = np.column_stack([cols[f"{vehicle}_x"], cols[f"{vehicle}_y"], np.full(t.size, HEIGHT_M)])
        # Defined level, the rigid body's axes are Motive's at rest: it turns about its own y (up).
        rot = Y_UP * Rotation.from_euler("z", cols[f"{vehicle}_theta"][:, None]) * Y_UP.inv()
        data += [*rot.as_quat().T, *Y_UP.apply(table).T]
        for kind, axis in [("Rotation", a) for a in "XYZW"] + [("Position", a) for a in "XYZ"]:
            types.append("Rigid Body"), names.append(body), ids.append(str(k + 1))
            kinds.append(kind), axes.append(axis)
    lines = [",".join(info), "", ",".join(types), ",".join(names), ",".join(ids), ",".join(kinds), ",".join(axes)]
    lines += [",".join(f"{x:.10g}" for x in row) for row in np.column_stack(data)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def imported(tmp_path_factory, hop) -> tuple[Path, str]:
    cols, meta = hop
    d = tmp_path_factory.mktemp("motive")
    out = d / "run.csv"
    result = run("import", motive_export(d / "take.csv", cols), "--problem", PROBLEM, "--out", out,
                 "--ab1", "Bumble", "--ab2", "Queen", "--start-angle", meta["start_angle_deg"],
                 "--release-angle", meta["release_angle_deg"], "--release-time", meta["release_time"])
    assert result.exit_code == 0, result.output
    return out, result.output


def test_the_y_up_frame_gives_the_planar_hop(imported, hop) -> None:
    out, output = imported
    cols, _ = hop
    rec = read_recording(out)
    np.testing.assert_allclose(rec.t, cols["t"], atol=1e-9)
    for c in ("ab1_x", "ab1_y", "ab1_theta", "ab2_x", "ab2_y", "ab2_theta"):
        np.testing.assert_allclose(rec.columns[c], cols[c], atol=2e-6, err_msg=c)
    assert "joint axis body +Y from the axis the bodies turn about (the export's Y-up frame)" in rec.meta[
        "tracking_ab1"]
    assert float(rec.meta["out_of_plane_ab1_m"]) < 1e-6 and float(rec.meta["tilt_ab2_deg"]) < 1e-4
    assert "plane: tilt AB1 0.00 deg, AB2 0.00 deg; out of plane AB1 0.0 mm, AB2 0.0 mm" in output


def test_q4_is_reconstructed_from_the_poses_up_to_the_release(imported, hop) -> None:
    out, output = imported
    cols, meta = hop
    rec = read_recording(out)
    assert "q4" not in rec.columns and "q4_cmd" not in rec.columns  # nothing measured is made up
    q = rec.columns["q4_pose"]
    before = rec.t <= float(meta["release_time"])
    assert np.isfinite(q[before]).all() and np.isnan(q[~before]).all()
    err = q[before] - cols["q4"][before]
    assert np.sqrt(np.mean(err**2)) < 0.006  # two headings' noise (0.003 rad each) and the encoder's step
    assert abs(np.mean(err)) < 0.002
    assert rec.meta["q4_pose"].startswith("not measured: AB1's q4 from the bodies' headings")
    assert "q4_pose is not measured: from the bodies' headings, up to the release" in output


def test_with_the_arms_log_the_import_diagnoses_as_nominal(imported, hop, tmp_path) -> None:
    out, _ = imported
    cols, _ = hop
    rec = read_recording(out)
    merged = {c: v for c, v in rec.columns.items() if c != "q4_pose"}
    merged["q4"], merged["q4_cmd"] = cols["q4"], cols["q4_cmd"]
    write_recording(tmp_path / "merged.csv", merged, {k: v for k, v in rec.meta.items() if k != "hopplan-recording"})
    assert_nominal(diagnosed(tmp_path / "merged.csv", PROBLEM, tmp_path)[0])


def test_without_a_logged_q4_the_import_diagnoses_as_nominal(imported, tmp_path) -> None:
    """What a mocap-only lab has: the import's own output, q4 reconstructed from the poses."""
    out, _ = imported
    diagnosis, report = diagnosed(out, PROBLEM, tmp_path)
    assert_nominal(diagnosis)
    assert diagnosis["estimated"]["joint_replayed_from"] == "q4_pose"
    assert "q4 not measured: reconstructed from the bodies' relative pose up to the release" in report
    assert any("its q4_pose column" in n for n in diagnosis["notes"]), diagnosis["notes"]


def test_a_wrong_tracking_axis_is_refused(hop, tmp_path) -> None:
    cols, _ = hop
    problem = tmp_path / "ames_irg_s3.toml"  # the rigid body's z axis as its joint axis: horizontal in Y-up
    problem.write_text(PROBLEM.read_text() + "\n[tracking.ab1]\nproximal_axis = [0.0, 0.0, 1.0]\n")
    out = tmp_path / "run.csv"
    result = run("import", motive_export(tmp_path / "take.csv", cols), "--problem", problem, "--out", out,
                 "--ab1", "Bumble", "--ab2", "Queen", "--start-angle", "-20", "--release-angle", "0")
    assert result.exit_code == 2, result.output
    assert "AB1's joint axis is 90 deg from the axis the bodies turn about" in result.output
    assert not out.exists()


@pytest.mark.parametrize(("edit", "extra", "message"), [
    (None, ("--release-time", "100"), "release_time 100 s (--release-time) is not inside the recording (0 to 4 s)"),
    ("apart", (), "the two bodies are 3.67 m apart at the start, but gripping one handrail they are at most 0.698 m"),
    ("sparse", (), "rigid body 'Bumble' in"),
])
def test_implausible_exports_are_refused(hop, tmp_path, edit, extra, message) -> None:
    cols, _ = hop
    cols = dict(cols)
    if edit == "apart":  # AB2's rigid body 3 m away: not gripping AB1's handrail
        cols["ab2_x"] = cols["ab2_x"] + 3.0
    if edit == "sparse":  # 2 Hz
        cols = {k: v[::50] for k, v in cols.items()}
    out = tmp_path / "run.csv"
    result = run("import", motive_export(tmp_path / "take.csv", cols), "--problem", PROBLEM, "--out", out,
                 "--ab1", "Bumble", "--ab2", "Queen", "--start-angle", "-20", "--release-angle", "0", *extra)
    assert result.exit_code == 2, result.output
    assert message in result.output
    if edit == "sparse":
        assert "2 Hz: too sparse to follow a toss (at least 5 Hz)" in result.output
    assert not out.exists()
