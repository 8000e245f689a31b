"""hopplan diagnose of a recording with poses only (a motion-capture lab: no q4, no q4_cmd).

q4 is reconstructed from the bodies' relative pose during the toss; after the release AB1's
arm is not observed: it is taken to brake as commanded where the servo model's toss matches
the poses, else AB1's channels are not fitted there. Such a recording must diagnose as
nominal when nominal, name what is concealed in it, and say that q4 was reconstructed.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hopplan.diagnose.effects import parse
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import POSE_COLUMNS, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import NPS, diagnosed, refused, run

RECONSTRUCTED = "q4 not measured: reconstructed from the bodies' relative pose up to the release"


def _poses_only(path: Path, *specs: str, seed: int, duration_s: float = 8.0, header: dict | None = None) -> Path:
    """A synthetic NPS recording with the effects `specs`, its q4 and q4_cmd columns removed."""
    model = HopModel(load_problem(NPS))
    cols, meta = synthesize(model, [parse(x, model) for x in specs], seed, duration_s=duration_s)
    write_recording(path, {c: cols[c] for c in ("t", *POSE_COLUMNS)}, {**meta, **(header or {})})
    return path


def test_a_nominal_pose_only_recording_names_nothing_and_says_q4_was_reconstructed(tmp_path: Path) -> None:
    out, report = diagnosed(_poses_only(tmp_path / "rec.csv", seed=1), NPS, tmp_path)
    assert out["effects"] == [], out["verdict"]
    assert out["verdict"].startswith("Nothing significant"), out["verdict"]
    assert out["estimated"]["joint_replayed_from"] == "q4_pose"
    assert abs(out["estimated"]["toss_start_s"] - 1.0) < 0.01  # the synthetic rest is 1 s
    assert RECONSTRUCTED in report
    assert any("reconstructed from the bodies' relative pose" in n for n in out["notes"]), out["notes"]
    assert "after the release AB1's arm is not observed: it is taken to brake as commanded, through the servo model " \
           "that the toss has checked" in out["notes"]
    assert out["not_fitted"]["time_offset"].startswith("neither q4 nor q4_cmd is recorded")
    assert (tmp_path / "d" / "trajectories.png").exists() and (tmp_path / "d" / "residuals.png").exists()


@pytest.mark.parametrize(("spec", "label", "truth"), [
    ("table_tilt=ax:0.0005,ay:-0.0003", "table_tilt", {"ax": 0.0005, "ay": -0.0003}),
    ("mass_error=vehicle:AB2,mass_kg:16", "mass_error(AB2)", {"mass_kg": 16.0}),
])
def test_a_concealed_effect_is_named_from_the_poses_alone(tmp_path: Path, spec: str, label: str, truth: dict) -> None:
    out, report = diagnosed(_poses_only(tmp_path / "rec.csv", spec, seed=2), NPS, tmp_path)
    assert [e["label"] for e in out["effects"]] == [label], out["verdict"]
    named = out["effects"][0]
    for name, value in truth.items():
        lo, hi = named["ci95"][name]
        assert lo <= value <= hi, (name, named["params"][name], lo, hi)
    assert RECONSTRUCTED in report


def test_a_pose_only_recording_without_its_release_time_is_refused(tmp_path: Path) -> None:
    rec = _poses_only(tmp_path / "rec.csv", seed=3, duration_s=4.0)
    text = rec.read_text().splitlines()
    rec.write_text("\n".join(line for line in text if not line.startswith("# release_time")) + "\n")
    result = run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "d")
    refused(result, "neither q4 nor q4_cmd is recorded", "release_time")
    assert not (tmp_path / "d").exists()


def test_a_joint_unlike_the_servo_models_leaves_ab1_unfitted_after_the_release(tmp_path: Path) -> None:
    """A servo that slows down before the release (not a hopplan command flown by the model): its brake
    is not trusted either, so AB1's channels are not fitted after the release, and nothing is invented."""
    out, _ = diagnosed(_poses_only(tmp_path / "rec.csv", "servo_slowdown=gain:5,max_rate:0.3", seed=5), NPS, tmp_path)
    assert any("AB1's channels are not fitted after 2.615 s (its arm is not observed then)" in n
               for n in out["notes"]), out["notes"]
    assert out["effects"] == [], out["verdict"]
    assert out["not_fitted"]["servo_slowdown"].startswith("q4_cmd is not recorded")
