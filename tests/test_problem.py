"""Bad problem files get one line naming the file and the field, exit code 2, no traceback."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.errors import InputError
from hopplan.problem import load_problem

from .conftest import AMES, NPS, refused

BAD = {
    "missing": (r"mass_kg = 10.0\n", "", "links.L1.mass_kg: missing value", 1),
    "negative": (r"mass_kg = 1.0\n", "mass_kg = -1.0\n", "links.L2.mass_kg", 1),
    "mistyped": (r"stall_torque_n_m = 8.4", 'stall_torque_n_m = "8.4"', "servo.stall_torque_n_m", 1),
    "unknown key": (r"gear_ratio = 225.0", "gear_ratio = 225.0\ngear_ration = 2", "servo.gear_ration: unknown key", 1),
    "start outside limits": (r"start_angle_deg = 90.0", "start_angle_deg = 100.0", "outside the q4 joint limits", 1),
    "bad servo name": (r'model = "position_loop"', 'model = "pid"', "servo.model", 1),
    "not toml": (r"\[servo\]\n", "[servo\n", "not valid TOML", 1),
    # non-finite numbers (issue 12): each names its own field
    "inf mass": (r"mass_kg = 10.0", "mass_kg = inf", "links.L1.mass_kg: Input should be a finite number", 1),
    "nan pose": (r"x_m = 0.0", "x_m = nan", "initial_pose.x_m: Input should be a finite number", 1),
    "inf heading": (r"theta_deg = 0.0", "theta_deg = -inf", "initial_pose.theta_deg: Input should be a finite", 1),
    "nan offset": (r"\[0.14, -0.025\]", "[0.14, nan]", "links.L1.joint_offset_m.1: Input should be a finite", 1),
    "nan lower limit": (r"lower_deg = -120.0", "lower_deg = nan", "joints.q4.lower_deg: Input should be a finite", 1),
    "inf upper limit": (r"upper_deg = 90.0", "upper_deg = inf", "joints.q4.upper_deg: Input should be a finite", 1),
    "-inf lower limit": (r"lower_deg = -120.0", "lower_deg = -inf", "joints.q4.lower_deg", 1),
    "nan gain": (r"kd_n_m_s_rad = 8.0", "kd_n_m_s_rad = nan", "servo.position_loop.kd_n_m_s_rad", 1),
    "inf tracking offset": (r"\[servo\]\n", "[tracking]\njoint_offset_deg = inf\n[servo]\n",
                            "tracking.joint_offset_deg: Input should be a finite", 1),
    # absurd sizes, refused before anything is allocated
    "huge mass": (r"mass_kg = 10.0", "mass_kg = 1e6", "links.L1.mass_kg: Input should be less than or equal to 1000",
                  1),
    "joint limit past a turn": (r"lower_deg = -120.0", "lower_deg = -400.0", "joints.q4.lower_deg", 1),
    "absurd kp": (r"kp_n_m_rad = 150.0", "kp_n_m_rad = 1e12", "servo: position_loop.kp_n_m_rad = 1e+12 N m/rad is "
                  "above stall_torque_n_m / encoder_resolution = 5469 N m/rad", 1),
    "command rate": (r"rate_hz = 100.0", "rate_hz = 1e9", "command.rate_hz: Input should be less than or equal to "
                     "10000", 1),
    "long run": (r"duration_s = 20.0\noutput", "duration_s = 1e9\noutput", "defaults.simulate.duration_s: Input "
                 "should be less than or equal to 3600", 1),
    "too many rows": (r"duration_s = 20.0\noutput_rate_hz = 100.0", "duration_s = 3600.0\noutput_rate_hz = 1000.0",
                      "defaults.simulate: duration_s 3600 s at 1000 Hz: 3.6e+06 samples, more than the 1000000", 1),
    "long plan run": (r"duration_s = 20.0(?= +# the verified)", "duration_s = 1e9",
                      "defaults.plan.duration_s: Input should be less than or equal to 3600", 1),
    # [physics] and [gripper] (issue 11: what a calibrated file holds, edited by hand)
    "tilt of 1 m/s^2": (r"\[servo\]\n", "[physics]\ntilt_m_s2 = [1.0, 0.0]\n[servo]\n",
                        "physics.tilt_m_s2.0: Input should be less than or equal to 0.1", 1),
    "negative latency": (r"\[servo\]\n", "[gripper]\nlatency_s = -0.01\n[servo]\n",
                         "gripper.latency_s: Input should be greater than or equal to 0", 1),
    "negative drag": (r"\[servo\]\n", "[physics]\ndrag_per_s = -0.1\n[servo]\n", "physics.drag_per_s", 1),
    "huge impulse": (r"\[servo\]\n", "[physics]\nrelease_impulse_n_s = [0.0, 5.0]\n[servo]\n",
                     "physics.release_impulse_n_s.1", 1),
    "q6 damping without a spring": (r"\[servo\]\n", "[physics]\nq6_damping_n_m_s_rad = 1.0\n[servo]\n",
                                    "physics: q6_damping_n_m_s_rad needs q6_stiffness_n_m_rad", 1),
    "unknown physics key": (r"\[servo\]\n", "[physics]\ntilt = [0.0, 0.0]\n[servo]\n",
                            "physics.tilt: unknown key", 1),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_problem_file_is_one_clear_line(tmp_path, case):
    pattern, repl, expected, count = BAD[case]
    text, n = re.subn(pattern, repl, NPS.read_text(), count=count)
    assert n == 1
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_problem(path)
    assert expected in str(err.value) and str(path) in str(err.value)

    result = CliRunner().invoke(build_app(), ["simulate", str(path), "--out", str(tmp_path / "o")])
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0] and str(path) in lines[0]
    assert "Traceback" not in result.output
    assert not (tmp_path / "o" / "trajectory.csv").exists()


def test_missing_file(tmp_path):
    result = CliRunner().invoke(build_app(), ["simulate", str(tmp_path / "nope.toml")])
    assert result.exit_code == 2
    assert "no such problem file" in result.stderr


def test_both_repository_problems_load():
    for path in (NPS, AMES):
        problem = load_problem(path)
        assert problem.joints.q4.lower_deg == -120.0 and problem.joints.q4.upper_deg == 90.0
        assert problem.sources.strip()


PLAN = ["plan", "--direction", "120", "--speed", "0.04"]
INF_UPPER = ("upper_deg = 90.0", "upper_deg = inf")


@pytest.mark.parametrize(("args", "edit", "expected"), [
    (PLAN, INF_UPPER, "joints.q4.upper_deg: Input should be a finite"),
    (["reach", "--step", "30"], INF_UPPER, "joints.q4.upper_deg: Input should be a finite"),
    (PLAN, ("rate_hz = 100.0", "rate_hz = 1e9"), "command.rate_hz: Input should be less than or equal to 10000"),
])
def test_plan_and_reach_refuse_what_crashed_them(tmp_path, args, edit, expected):
    """Issue 12: +-inf limits gave a pydantic traceback in plan and an OverflowError in reach, and
    [command] rate_hz = 1e9 was OOM-killed in plan."""
    path = tmp_path / "bad.toml"
    text = NPS.read_text()
    assert edit[0] in text
    path.write_text(text.replace(*edit, 1))
    result = CliRunner().invoke(build_app(), [args[0], str(path), *args[1:], "--out", str(tmp_path / "o")])
    refused(result, str(path), expected)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]
