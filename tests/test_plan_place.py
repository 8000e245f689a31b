"""Plans to a place (`hopplan plan --to X,Y [--within S]`): AB1's CoM passes within 1 cm of a table
point, on a level table and with a tilt and drag, checked on the reference simulator's written hop."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hopplan.model import model_of
from hopplan.plan import release_map as rmap
from hopplan.plan.place import TOLERANCE_M, Place, fastest_toward, launch_for, plan_to
from hopplan.plan.seeds import crossings
from hopplan.problem import load_problem
from hopplan.scenario import NOMINAL, Physics, translate
from hopplan.simulate import simulate

from .conftest import AMES, NPS, one_line, refused, run

TILTED = Physics(accel_m_s2=(2e-4, -1e-4), drag_per_s=0.002)  # a table tilted by ~0.0013 deg, and air drag
# (problem, point [m], start angle [deg] or None, physics): hops of 1.25-1.5 m on both problem files
PLACES = [
    (NPS, (-0.9, -1.2), 90, NOMINAL), (NPS, (-0.9, -1.2), None, TILTED), (NPS, (1.5, -0.5), None, TILTED),
    (AMES, (-0.8, 1.0), None, NOMINAL), (AMES, (-0.8, 1.0), None, TILTED),
]


def _written_pass(pp) -> tuple[float, float]:
    """The closest approach [m] and its time [s] of AB1's CoM in the reference simulator's hop of the
    plan (its columns at 100 Hz, the physics on), independent of the planner's closed-form coast."""
    cmd = pp.plan.command
    t = np.arange(0.0, pp.passed.time_s + 2.0, 0.01)
    hop = simulate(pp.plan.model, cmd, servo=pp.plan.servo, physics=pp.physics, release_time_s=cmd.gripper_open_s,
                   times=t)
    d = np.hypot(hop.columns["ab1_com_x"] - pp.place.x_m, hop.columns["ab1_com_y"] - pp.place.y_m)
    k = int(np.argmin(d))
    return float(d[k]), float(t[k])


@pytest.mark.parametrize("path, point, start, physics", PLACES,
                         ids=lambda c: getattr(c, "stem", None) or ("tilted" if c == TILTED else None))
def test_the_hop_passes_the_place(path, point, start, physics):
    model = model_of(load_problem(path))
    pp = plan_to(model, Place(*point), physics=physics, start_rad=None if start is None else math.radians(start))
    miss, when = _written_pass(pp)
    assert miss <= TOLERANCE_M
    assert pp.passed.miss_m == pytest.approx(miss, abs=1e-3)  # the coast's closed form agrees with the simulator
    assert when == pytest.approx(pp.passed.time_s, abs=0.05)
    assert np.hypot(*(np.array(pp.release.ab1_com_m) - point)) > 1.2  # a hop of 1.25-1.5 m
    assert set(pp.family) == {"ideal", "position_loop x0.4", "position_loop x1", "position_loop x2.5"}
    assert all(p.miss_m < TOLERANCE_M for p in pp.family.values())


def test_tilt_and_drag_need_another_aim():
    """The plan for the level table misses by decimetres on the tilted one: the aim is not a straight line."""
    model = model_of(load_problem(NPS))
    level = plan_to(model, Place(-0.9, -1.2))
    tilted = plan_to(model, Place(-0.9, -1.2), physics=TILTED)
    assert tilted.passed.miss_m <= TOLERANCE_M
    cmd = level.plan.command
    t = np.arange(0.0, level.passed.time_s + 10.0, 0.05)
    hop = simulate(model, cmd, physics=TILTED, release_time_s=cmd.gripper_open_s, times=t)
    miss = np.min(np.hypot(hop.columns["ab1_com_x"] + 0.9, hop.columns["ab1_com_y"] + 1.2))
    assert miss > 0.1
    turn = math.remainder(tilted.plan.target.direction_rad - level.plan.target.direction_rad, math.tau)
    assert abs(math.degrees(turn)) > 2.0


def test_within_and_a_given_speed():
    model = model_of(load_problem(NPS))
    pp = plan_to(model, Place(-0.9, -1.2, within_s=60.0), speed_m_s=0.03, start_rad=math.radians(90))
    assert pp.passed.time_s <= 60.0 and pp.passed.miss_m <= TOLERANCE_M
    assert pp.plan.target.speed_m_s == pytest.approx(0.03, rel=0.05)  # the launch asked of the planner


def test_launch_for_puts_the_coast_on_the_point():
    p0, point, t = np.array([0.1, -0.2]), np.array([-0.9, -1.2]), np.array([20.0, 45.0])
    for physics in (NOMINAL, TILTED, Physics(drag_per_s=0.01, drag_xy_per_s=(0.003, 0.0))):
        v = launch_for(p0, 1.5, t, physics, point)
        for vk, tk in zip(v, t):
            x = translate(p0, vk, np.array([tk - 1.5]), physics, "AB1")[0][0]
            np.testing.assert_allclose(x, point, atol=1e-12)


def test_fastest_toward_is_the_screen_of_the_planner():
    """The direction table is what the planner's screen (seeds.crossings) finds toward each direction."""
    model = model_of(load_problem(NPS))
    pairs = rmap.pairs(model, math.radians(90))
    angle = np.arctan2(pairs.unit[:, 1], pairs.unit[:, 0])
    directions = np.radians(np.arange(-180.0, 180.0, 3.7).round(1))
    got = fastest_toward(model, directions, math.radians(90))
    for d, g in zip(directions, got):
        meets = crossings(pairs, np.remainder(angle - d + math.pi, math.tau) - math.pi)
        assert g == (pairs.max_speed[meets].max() if meets.size else 0.0)
    assert (got > 0).any() and (got == 0).any()  # from a fixed start some directions are out of reach


def test_cli_to_writes_the_pass(tmp_path):
    out = tmp_path / "to"
    r = run("plan", NPS, "--to", "-0.9,-1.2", "--within", "60", "--start-angle", "90", "--out", out)
    assert r.exit_code == 0, r.output
    assert "passes (-0.9, -1.2) m" in r.output
    doc = json.loads((out / "plan.json").read_text())
    to = doc["to"]
    assert (to["x"], to["y"], to["within_s"], to["tolerance_m"]) == (-0.9, -1.2, 60.0, TOLERANCE_M)
    assert to["miss_m"] <= TOLERANCE_M and to["arrival_time_s"] <= 60.0
    assert to["worst_family_miss_m"] == max(to["family_miss_m"].values())
    assert doc["status"] == "ok" and doc["verified"]["ab1_speed"] > 0
    lines = [x for x in (out / "trajectory.csv").read_text().splitlines() if not x.startswith("#")]
    rows = dict(zip(lines[0].split(","), np.loadtxt(lines[1:], delimiter=",").T))
    assert rows["t"][-1] >= to["arrival_time_s"]  # the written hop reaches the pass
    k = np.argmin(np.abs(rows["t"] - to["arrival_time_s"]))
    assert math.hypot(rows["ab1_com_x"][k] + 0.9, rows["ab1_com_y"][k] + 1.2) <= 2 * TOLERANCE_M


def test_cli_plans_with_the_problem_files_physics(tmp_path):
    """A problem file with a [physics] table (what diagnose --calibrated writes): --to aims the coast
    with its tilt and drag, and the written hop, flown with them, passes the point."""
    tilted = tmp_path / "tilted.toml"
    tilted.write_text(NPS.read_text() + "\n[physics]\ntilt_m_s2 = [2e-4, -1e-4]\ndrag_per_s = 0.002\n")
    out = tmp_path / "to"
    r = run("plan", tilted, "--to", "-0.9,-1.2", "--out", out)
    assert r.exit_code == 0, r.output
    to = json.loads((out / "plan.json").read_text())["to"]
    assert to["physics"]["accel_m_s2"] == [2e-4, -1e-4] and to["physics"]["drag_per_s"] == 0.002
    assert to["miss_m"] <= TOLERANCE_M
    lines = [x for x in (out / "trajectory.csv").read_text().splitlines() if not x.startswith("#")]
    rows = dict(zip(lines[0].split(","), np.loadtxt(lines[1:], delimiter=",").T))
    assert np.min(np.hypot(rows["ab1_com_x"] + 0.9, rows["ab1_com_y"] + 1.2)) <= TOLERANCE_M


def test_cli_unreachable_places_exit_3_with_the_closest_approach(tmp_path):
    out = tmp_path / "none"
    late = one_line(run("plan", NPS, "--to", "-0.9,-1.2", "--within", "10", "--start-angle", "90", "--out", out),
                    3, "not reachable", "the time runs out first", "the closest approach is", "at t = ")
    assert float(late.split("the closest approach is ")[1].split(" m")[0]) > 0.5
    one_line(run("plan", AMES, "--to", "-1,1.2", "--speed", "0.02", "--within", "20", "--out", out), 3,
             "not reachable", "the closest approach is")
    assert not out.exists()  # nothing is written for a point out of reach


@pytest.mark.parametrize("args, words", [
    (("--to", "-0.9,-1.2", "--direction", "10"), ("--direction", "--to", "not both")),
    (("--to", "-0.9;-1.2"), ("--to", "X,Y")),
    (("--to", "nan,1"), ("--to", "finite")),
    (("--to", "1,1", "--within", "-3"), ("--within",)),
    (("--direction", "10", "--speed", "0.02", "--within", "5"), ("--within needs --to",)),
    (("--direction", "10",), ("--direction and --speed",)),
])
def test_cli_bad_place_options(tmp_path, args, words):
    refused(run("plan", NPS, *args, "--out", tmp_path / "bad"), *words)
