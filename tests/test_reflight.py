"""A plan's commands.csv flown in the MuJoCo engine by servos the planner never checked
(hopplan.engines.reflight), and the commands.csv reader it uses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install 'hopplan[validation]')")

from hopplan.commands import COLUMNS, read_commands_csv
from hopplan.engines import mujoco as engine
from hopplan.engines import reflight as rf
from hopplan.errors import InputError
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import AMES, run


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    """Ames toward 127 deg at 0.02 m/s, start free (a 1 s toss): plan.json and commands.csv."""
    out = tmp_path_factory.mktemp("reflight") / "ames_127"
    result = run("plan", AMES, "--direction", "127", "--speed", "0.02", "--out", out)
    assert result.exit_code == 0, result.output
    return out


def test_a_plan_flies_true_in_mujoco_on_servos_it_never_saw(planned: Path, tmp_path: Path) -> None:
    """Every tracker (PD at 10x, 2x, 0.5x and 1x the problem's gains, torque-speed clipped) launches
    AB1 inside the family tolerance, the near-ideal one inside the own-servo tolerance; the table
    is written with one row per plan."""
    r = rf.reflight(AMES, planned)
    d = load_problem(AMES).defaults.plan
    assert set(r.misses) == set(rf.TRACKERS)
    for speed, direction in r.misses.values():
        assert abs(speed) <= d.family_speed_tolerance_frac and abs(direction) <= d.family_direction_tolerance_deg
    speed, direction = r.misses["near-ideal PD (x10)"]
    assert abs(speed) <= d.speed_tolerance_frac and abs(direction) <= d.direction_tolerance_deg
    out = tmp_path / "reflight.md"
    rf.main([str(out), f"{AMES}:{planned}"])
    rows = [line for line in out.read_text().splitlines() if line.startswith("| ames_127")]
    assert len(rows) == 1 and rows[0].count(" deg |") >= len(rf.TRACKERS)


def test_the_file_opens_the_gripper_where_the_plan_releases(planned: Path) -> None:
    """The open command is a row of commands.csv, and MuJoCo parts the vehicles there: at the
    release plan.json names (latency 0)."""
    j = json.loads((planned / "plan.json").read_text())
    cmd = read_commands_csv(planned / "commands.csv")
    assert cmd.gripper_open_s == pytest.approx(j["gripper"]["open_time_s"], abs=1e-9)
    assert cmd.gripper_open_s == pytest.approx(j["release_time_s"], abs=1e-9)
    model = HopModel(load_problem(AMES))
    flight = engine.fly(model, cmd, duration_s=cmd.gripper_open_s + 0.01, open_time_s=cmd.gripper_open_s)
    assert flight.separation_time_s - flight.rest_s == pytest.approx(j["release_time_s"], abs=1e-9)


def test_the_engine_parts_the_vehicles_the_gripper_latency_after_the_open_command(planned: Path,
                                                                                   tmp_path: Path) -> None:
    late = tmp_path / "late.toml"
    late.write_text(AMES.read_text().replace("[command]", "[gripper]\nlatency_s = 0.05\n\n[command]", 1))
    cmd = read_commands_csv(planned / "commands.csv")
    flight = engine.fly(HopModel(load_problem(late)), cmd, duration_s=cmd.gripper_open_s + 0.1,
                        open_time_s=cmd.gripper_open_s)
    assert flight.separation_time_s - flight.release_time_s == pytest.approx(0.05, abs=1e-9)


@pytest.mark.parametrize(("edit", "words"), [
    (lambda rows: [rows[0].replace("q4dot_cmd", "rate"), *rows[1:]], "columns"),
    (lambda rows: [rows[0], rows[2], rows[1], *rows[3:]], "increase"),
    (lambda rows: rows[:1] + [r[:-1] + "0" for r in rows[1:]], "no row opens"),
    (lambda rows: [*rows[:3], rows[3].replace(rows[3].split(",")[1], "nan", 1), *rows[4:]], "line 4"),
], ids=["column", "order", "gripper", "nan"])
def test_a_bad_commands_file_is_one_clear_error(planned: Path, tmp_path: Path, edit, words: str) -> None:
    rows = (planned / "commands.csv").read_text().splitlines()
    assert rows[0].split(",") == list(COLUMNS)
    bad = tmp_path / "commands.csv"
    bad.write_text("\n".join(edit(rows)) + "\n")
    with pytest.raises(InputError, match=words) as info:
        read_commands_csv(bad)
    assert str(bad) in str(info.value) and "\n" not in str(info.value)
    assert np.isfinite(read_commands_csv(planned / "commands.csv").q).all()
