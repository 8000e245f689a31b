"""Bad problem files get one line naming the file and the field, exit code 2, no traceback."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.errors import InputError
from hopplan.problem import load_problem

from .conftest import AMES, NPS

BAD = {
    "missing": (r"mass_kg = 10.0\n", "", "links.L1.mass_kg: missing value", 1),
    "negative": (r"mass_kg = 1.0\n", "mass_kg = -1.0\n", "links.L2.mass_kg", 1),
    "mistyped": (r"stall_torque_n_m = 8.4", 'stall_torque_n_m = "8.4"', "servo.stall_torque_n_m", 1),
    "unknown key": (r"gear_ratio = 225.0", "gear_ratio = 225.0\ngear_ration = 2", "servo.gear_ration: unknown key", 1),
    "start outside limits": (r"start_angle_deg = 90.0", "start_angle_deg = 100.0", "outside the q4 joint limits", 1),
    "bad servo name": (r'model = "position_loop"', 'model = "pid"', "servo.model", 1),
    "not toml": (r"\[servo\]\n", "[servo\n", "not valid TOML", 1),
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
