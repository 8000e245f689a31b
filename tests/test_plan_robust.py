"""Robust plans: the command is the plan, the release is in a settled cruise, and every servo of
the family (ideal; position loop at 0.4x, 1x, 2.5x gains) launches AB1 within the tolerance."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from typer.testing import CliRunner

from hopplan import plan as P
from hopplan.cli import build_app
from hopplan.errors import VerificationError
from hopplan.model import model_of
from hopplan.plan.robust import FAMILY_GAINS, decay_rate, settle_time_s
from hopplan.problem import load_problem
from hopplan.servo import PositionLoopServo
from hopplan.simulate import launch

from .conftest import AMES, NPS

rad = math.radians
# (problem, direction [deg], speed [m/s], start angle [deg] or None: free); both signs of q4 rate
ROBUST = [
    (NPS, -127.5, 0.05, 90), (NPS, 67, 0.02, 90), (NPS, -60, 0.05, None), (NPS, 12, 0.05, None),
    (NPS, -46, 0.05, None), (AMES, -23, 0.02, -20), (AMES, -53, 0.05, None), (AMES, 7, 0.05, None),
    (AMES, 127, 0.02, None), (NPS, 110, 0.04, None), (AMES, 103, 0.02, None),
]


@pytest.fixture(scope="module", params=ROBUST, ids=lambda c: f"{c[0].stem}-{c[1]}deg-{c[2]}ms-start{c[3]}")
def planned(request):
    path, direction, speed, start = request.param
    problem = load_problem(path)
    return problem, P.plan(model_of(problem), P.Target.from_degrees(direction, speed),
                           start_rad=None if start is None else rad(start))


def test_every_servo_of_the_family_hits_the_target(planned):
    problem, p = planned
    d = problem.defaults.plan
    speed_err, dir_err = p.errors
    assert abs(speed_err) <= d.speed_tolerance_frac and abs(dir_err) <= d.direction_tolerance_deg
    members = p.robustness.members
    assert set(members) == {"ideal", *(f"position_loop x{g:g}" for g in FAMILY_GAINS)}
    for m in members.values():
        assert abs(m.speed_error_frac) <= d.family_speed_tolerance_frac
        assert abs(m.direction_error_deg) <= d.family_direction_tolerance_deg


def test_release_is_in_a_settled_cruise(planned):
    """The command holds the release rate for the settle time (at least the family's) before the
    release, and each position loop releases at that rate (the launch does not depend on its transient)."""
    _, p = planned
    cmd = p.command
    settle = p.robustness.settle_s
    assert settle >= settle_time_s(p.model)
    for t in np.linspace(cmd.release_time_s - settle, cmd.release_time_s, 5):
        assert cmd.at(t)[1] == pytest.approx(cmd.release_rate_rad_s, rel=1e-9)
        assert abs(cmd.at(t)[2]) < 1e-3  # rad/s^2: the ramp has ended (to IPOPT tolerance)
    for name, m in p.robustness.members.items():
        assert m.release.rate_rad_s == pytest.approx(cmd.release_rate_rad_s, rel=0.01), name


def test_a_slow_release_gets_a_longer_cruise_instead_of_no_plan(nps):
    """NPS toward 110 deg at 0.04 m/s (start free): the release rate is slow (~25 deg/s) next to the
    ramp's transient, and after 3 time constants the softest loop is still ~1.9 % slow. The
    cruise is lengthened by the time that loop needs to decay that miss (not a fragile plan, not
    exit 4), and every member is then on the target."""
    model = model_of(nps)
    p = P.plan(model, P.Target.from_degrees(110, 0.04))
    r = p.robustness
    assert r.settle_s > 1.2 * settle_time_s(model)
    assert r.worst_speed_frac <= 0.5 * nps.defaults.plan.family_speed_tolerance_frac
    assert p.to_json()["robustness"]["settle_time_s"] == r.settle_s
    cmd = p.command
    for t in np.linspace(cmd.release_time_s - r.settle_s, cmd.release_time_s, 5):
        assert cmd.at(t)[1] == pytest.approx(cmd.release_rate_rad_s, rel=1e-9)


def test_a_softer_servo_outside_the_family_still_flies_true(nps):
    """Flown by a position loop at 0.6x gains, a servo the plan was never checked on, the launch
    is within the family tolerance too."""
    model = model_of(nps)
    p = P.plan(model, P.Target.from_degrees(-127.5, 0.05), start_rad=rad(90))
    pl = nps.servo.position_loop
    soft = PositionLoopServo(0.6 * pl.kp_n_m_rad, 0.6 * pl.kd_n_m_s_rad, nps.servo)
    rel = launch(model, p.command, servo=soft, release_time_s=p.command.release_time_s)
    speed_err, dir_err = P.misses(p.target, np.array(rel.ab1.velocity_m_s))
    assert abs(speed_err) <= nps.defaults.plan.family_speed_tolerance_frac
    assert abs(dir_err) <= nps.defaults.plan.family_direction_tolerance_deg


def test_settle_time_from_the_servo_model(nps):
    """Three time constants of the softest loop (0.4x) at the largest inertia: an underdamped
    PD decays at kd / 2I, an overdamped one at its slow pole."""
    assert decay_rate(100.0, 2.0, 0.5) == pytest.approx(2.0)
    assert decay_rate(1.0, 10.0, 1.0) == pytest.approx((10 - math.sqrt(96)) / 2)
    pl = nps.servo.position_loop
    settle = settle_time_s(model_of(nps))
    assert 0.2 < settle < 3.0
    assert settle >= 3.0 / decay_rate(pl.kp_n_m_rad, pl.kd_n_m_s_rad, 0.5) - 1e-9  # slower than own gains


def test_cli_plan_json_has_the_robustness_and_the_command_is_the_plan(tmp_path):
    out = tmp_path / "plan"
    result = CliRunner().invoke(build_app(), ["plan", str(NPS), "--direction", "67", "--speed", "0.02",
                                              "--start-angle", "90", "--out", str(out)])
    assert result.exit_code == 0, result.output
    j = json.loads((out / "plan.json").read_text())
    r = j["robustness"]
    assert len(r["members"]) == 4 and r["worst_speed_error_frac"] <= r["speed_tolerance_frac"] == 0.015
    assert r["worst_direction_error_deg"] <= r["direction_tolerance_deg"] == 1.0
    assert r["settle_time_s"] > 0
    assert abs(j["errors"]["speed_frac"]) <= 0.005 and abs(j["errors"]["direction_deg"]) <= 0.3
    # the planned curve of joint.png is the command: commands.csv agrees with it to 0.1 deg
    rows = np.genfromtxt(out / "commands.csv", delimiter=",", names=True)
    problem = load_problem(NPS)
    p = P.plan(model_of(problem), P.Target.from_degrees(67, 0.02), start_rad=rad(90))
    planned = p.planned()
    q_file = np.interp(planned["t"], rows["t"], rows["q4_cmd"])
    assert np.max(np.abs(np.degrees(q_file - planned["q4"]))) < 0.1


def test_no_robust_plan_is_exit_4_with_the_spread(tmp_path):
    """A family tolerance no plan can meet: exit 4 naming every member's miss, and nothing written."""
    text = NPS.read_text().replace("family_speed_tolerance_frac = 0.015", "family_speed_tolerance_frac = 1e-7")
    path = tmp_path / "strict.toml"
    path.write_text(text)
    problem = load_problem(path)
    with pytest.raises(VerificationError, match="no robust plan"):
        P.plan(model_of(problem), P.Target.from_degrees(-127.5, 0.05), start_rad=rad(90))
    out = tmp_path / "plan"
    result = CliRunner().invoke(build_app(), ["plan", str(path), "--direction", "-127.5", "--speed", "0.05",
                                              "--start-angle", "90", "--out", str(out)])
    assert result.exit_code == 4, result.output
    assert "servo family spreads" in result.stderr and "position_loop x0.4" in result.stderr
    assert not out.exists()


def test_gripper_latency_opens_earlier_and_separates_where_the_plan_wants(tmp_path):
    """[gripper] latency_s = 0.05: commands.csv opens the gripper 0.05 s before the release, the
    simulator parts the vehicles 0.05 s after the open command, and the plan still verifies."""
    text = NPS.read_text().replace("[command]", "[gripper]\nlatency_s = 0.05\n\n[command]", 1)
    path = tmp_path / "late.toml"
    path.write_text(text)
    late = load_problem(path)
    assert late.gripper.latency_s == 0.05 and load_problem(NPS).gripper.latency_s == 0.0
    model = model_of(late)
    p = P.plan(model, P.Target.from_degrees(67, 0.02), start_rad=rad(90))
    cmd = p.command
    assert cmd.gripper_open_s == pytest.approx(cmd.release_time_s - 0.05)
    s = cmd.sample(late.command.rate_hz)
    first_open = s["t"][np.argmax(s["gripper_open"])]
    # the open command is a sample of commands.csv (the toss starts after a rest of under one
    # period), so a servo interface that opens the gripper at a sample opens it when the plan does
    assert first_open == pytest.approx(cmd.gripper_open_s, abs=1e-9)
    assert 0.0 <= cmd.lead_s < 1 / late.command.rate_hz
    assert cmd.at(cmd.lead_s + 1e-9)[1] == pytest.approx(0.0, abs=1e-6)
    d = late.defaults.plan
    assert abs(p.errors[0]) <= d.speed_tolerance_frac and abs(p.errors[1]) <= d.direction_tolerance_deg
    assert p.to_json()["gripper"] == {"open_time_s": cmd.gripper_open_s, "latency_s": 0.05}
    # the simulator applies the latency: with the open command at the release instant the
    # vehicles part 0.05 s into the brake, and AB1 leaves slower
    rel = launch(model, cmd, release_time_s=cmd.release_time_s)
    assert rel.ab1.speed_m_s < 0.98 * p.release.ab1.speed_m_s
