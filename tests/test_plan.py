"""The planner: feasible targets verified within tolerance and limits, unreachable ones exit 3."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hopplan import plan as P
from hopplan.commands import COLUMNS, make_command, write_commands_csv
from hopplan.errors import UnreachableError, VerificationError
from hopplan.limits import (
    BRAKE,
    COMMAND_VELOCITY,
    DIRECTION,
    RUN_UP,
    TORQUE_SPEED,
    distance_to_reach,
    rate_within,
    run_up,
    torque_limits,
)
from hopplan.model import HopModel, model_of
from hopplan.plan.robust import settle_time_s
from hopplan.problem import load_problem
from hopplan.servo import make_servo
from hopplan.simulate import launch, simulate

from .conftest import AMES, NPS, run

rad = math.radians
FIXED_KEYS = {"target", "start_angle_deg", "release_angle_deg", "release_rate_deg_s", "release_time_s",
              "initial_pose", "verified", "status"}
# (problem, direction [deg], speed [m/s], start angle [deg] or None: the planner picks it)
FEASIBLE = [
    (NPS, -143, 0.015, 90), (NPS, 67, 0.02, 90), (NPS, 67, 0.05, 90),
    (NPS, -143, 0.03, None), (NPS, -23, 0.05, None), (NPS, 127, 0.02, None), (NPS, 37, 0.02, None),
    (AMES, -23, 0.02, -20), (AMES, -23, 0.05, -20),
    (AMES, -53, 0.05, None), (AMES, 127, 0.02, None), (AMES, 157, 0.02, None), (AMES, 7, 0.05, None),
]


@pytest.fixture(scope="module", params=FEASIBLE, ids=lambda c: f"{c[0].stem}-{c[1]}deg-{c[2]}ms-start{c[3]}")
def planned(request):
    path, direction, speed, start = request.param
    problem = load_problem(path)
    result = P.plan(model_of(problem), P.Target.from_degrees(direction, speed),
                    start_rad=None if start is None else rad(start))
    return problem, result, start


def test_verified_launch_meets_the_tolerance(planned):
    problem, result, start = planned
    d = problem.defaults.plan
    # Fly the accepted command again, independently of the planner's own check.
    rel = launch(HopModel(problem), result.command, servo=make_servo(problem),
                 release_time_s=result.command.release_time_s)
    v = np.array(rel.ab1.velocity_m_s)
    speed_err = (np.hypot(*v) - result.target.speed_m_s) / result.target.speed_m_s
    dir_err = math.degrees(math.remainder(math.atan2(v[1], v[0]) - result.target.direction_rad, math.tau))
    assert abs(speed_err) <= d.speed_tolerance_frac
    assert abs(dir_err) <= d.direction_tolerance_deg
    if start is not None:
        assert result.command.start_rad == pytest.approx(rad(start), abs=1e-12)
    q4 = problem.joints.q4
    assert q4.lower <= result.command.start_rad <= q4.upper
    assert q4.lower <= result.command.release_rad <= q4.upper
    j = result.to_json()
    assert set(j) >= FIXED_KEYS and j["status"] == "ok"
    # the plan's own flight ran at robust.FLIGHT_RTOL = 1e-6, this one at the simulator's 1e-9
    assert j["verified"]["ab1_speed"] == pytest.approx(np.hypot(*v), rel=1e-5)


def test_commands_file_stays_within_the_command_limits(planned, tmp_path):
    problem, result, _ = planned
    c, q4 = problem.command, problem.joints.q4
    path = tmp_path / "commands.csv"
    write_commands_csv(result.command, path, c.rate_hz)
    header = path.read_text().splitlines()[0].split(",")
    assert tuple(header) == COLUMNS
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    t, q, qd, qdd, grip = data.T
    np.testing.assert_allclose(np.diff(t), 1.0 / c.rate_hz, atol=1e-9)
    assert np.all((q >= q4.lower - 1e-9) & (q <= q4.upper + 1e-9))
    assert np.max(np.abs(qd)) <= c.max_velocity_rad_s * (1 + 1e-9)
    assert np.max(np.abs(qdd)) <= c.max_acceleration_rad_s2 * (1 + 1e-9)
    jerk = np.diff(qdd) / np.diff(t)  # the file's own jerk, by differencing its accelerations
    assert np.max(np.abs(jerk)) <= c.max_jerk_rad_s3 * (1 + 1e-5)
    assert set(np.unique(grip)) == {0.0, 1.0}
    first_open = t[np.argmax(grip == 1)]
    assert np.all(grip[t >= first_open] == 1)
    assert first_open == pytest.approx(result.command.release_time_s, abs=1.0 / c.rate_hz)
    # Braked to rest: the last sample lies within one command period of the brake's end.
    assert t[-1] >= result.command.end_time_s - 1.0 / c.rate_hz
    assert abs(qd[-1]) <= c.max_acceleration_rad_s2 / c.rate_hz


def test_simulated_torque_inside_the_torque_speed_curve(planned):
    problem, result, _ = planned
    cmd = result.command
    hop = simulate(HopModel(problem), cmd, servo=make_servo(problem), release_time_s=cmd.release_time_s,
                   duration_s=cmd.end_time_s + 0.2, output_rate_hz=200.0)
    lo, hi = np.array([torque_limits(problem.servo, w) for w in hop.columns["q4dot"]]).T
    tau = hop.columns["tau4"]
    assert np.all(tau <= hi + 1e-9) and np.all(tau >= lo - 1e-9)
    assert np.max(np.abs(hop.columns["q4dot"])) <= problem.servo.no_load_speed_rad_s
    # The plan itself kept the servo limits at every node.
    sol = result.solution
    plo, phi = np.array([torque_limits(problem.servo, w) for w in sol.q4dot]).T
    assert np.all(sol.tau <= phi + 1e-6) and np.all(sol.tau >= plo - 1e-6)


def test_same_input_gives_the_same_plan(nps):
    target = P.Target.from_degrees(-23, 0.05)
    a, b = (P.plan(model_of(nps), target).to_json() for _ in range(2))
    for j in (a, b):
        j["solver"].pop("timings_s")
    assert a == b


def test_warm_started_neighbour_plan_verifies(ames):
    first = P.plan(model_of(ames), P.Target.from_degrees(-53, 0.05))
    target = P.Target.from_degrees(-51, 0.048)
    warm = P.plan(model_of(ames), target, warm=first)
    assert max(abs(warm.errors[0]) / ames.defaults.plan.speed_tolerance_frac,
               abs(warm.errors[1]) / ames.defaults.plan.direction_tolerance_deg) <= 1.0
    assert warm.target == target


@pytest.mark.parametrize("start", [90, None])
def test_planned_launch_is_the_simulated_one_with_an_ideal_servo(nps, start):
    """The collocation's launch equals the simulator's when the joint follows the command exactly."""
    result = P.plan(model_of(nps), P.Target.from_degrees(67, 0.03), start_rad=None if start is None else rad(start),
                    servo=make_servo(nps, "ideal"))
    assert result.verifications == 1
    np.testing.assert_allclose(result.release.ab1.velocity_m_s, result.solution.v_ab1, rtol=0, atol=1e-7)
    np.testing.assert_allclose(result.release.ab2.velocity_m_s, result.solution.v_ab2, rtol=0, atol=1e-7)
    assert result.release.ab1.spin_rad_s == pytest.approx(result.solution.spin_ab1_rad_s, abs=1e-6)
    # the flight at robust.FLIGHT_RTOL = 1e-6 turns the body to a few 1e-6 rad
    assert abs(result.errors[0]) < 1e-5 and abs(result.errors[1]) < 1e-3


def test_correction_loop_meets_a_tight_tolerance(nps):
    """With a tolerance far below the servo's lag, the aim is corrected from the measured miss."""
    tight = nps.model_copy(update={"defaults": nps.defaults.model_copy(update={
        "plan": nps.defaults.plan.model_copy(update={"speed_tolerance_frac": 0.001,
                                                     "direction_tolerance_deg": 0.02})})})
    target = P.Target.from_degrees(67, 0.05)
    loose = P.plan(model_of(nps), target, start_rad=rad(90))
    result = P.plan(model_of(tight), target, start_rad=rad(90))
    speed_err, dir_err = result.errors
    assert abs(speed_err) <= 0.001 and abs(dir_err) <= 0.02
    assert abs(loose.errors[0]) > 0.001  # the first aim alone misses the tight tolerance
    assert result.verifications >= 2 and np.hypot(*result.correction) > 0


def test_cli_writes_the_plan_files(tmp_path):
    out = tmp_path / "plan"
    result = run("plan", NPS, "--direction", 67, "--speed", 0.03, "--start-angle", 90, "--out", out, "--animate")
    assert result.exit_code == 0, result.output
    assert "verified" in result.stdout
    j = json.loads((out / "plan.json").read_text())
    assert set(j) >= FIXED_KEYS
    assert {"direction_deg", "speed"} == set(j["target"]) and j["target"]["speed"] == 0.03
    assert {"x", "y", "theta_deg"} == set(j["initial_pose"])
    assert {"ab1_direction_deg", "ab1_speed", "ab1_spin_deg_s", "ab2_direction_deg", "ab2_speed"} <= set(j["verified"])
    assert j["start_angle_deg"] == pytest.approx(90.0)
    assert abs(j["errors"]["speed_frac"]) <= 0.03 and abs(j["errors"]["direction_deg"]) <= 1.5
    assert j["limits"]["command_jerk_deg_s3"]["used_frac"] <= 1 + 1e-5
    for name in ("commands.csv", "trajectory.csv", "summary.json", "ghost.png", "joint.png", "hop.gif", "plan.json"):
        assert (out / name).stat().st_size > 0
    assert not list(out.glob(".*part*"))


@pytest.mark.parametrize(("path", "args", "binding"), [
    (NPS, ("--direction", -100, "--speed", 0.04, "--start-angle", 90), DIRECTION),  # direction out of reach
    (NPS, ("--direction", 157, "--speed", 0.05, "--start-angle", 90), RUN_UP),  # too fast: ramp and cruise
    (AMES, ("--direction", 157, "--speed", 0.5), RUN_UP),  # far too fast, start free
    (NPS, ("--direction", -110, "--speed", 0.04), COMMAND_VELOCITY),  # too fast, start free
])
def test_unreachable_target_is_exit_3_with_the_closest_launch(tmp_path, path, args, binding):
    result = run("plan", path, *args, "--out", tmp_path / "plan")
    assert result.exit_code == 3, result.output
    err = result.stderr
    assert err.count("\n") == 1 and "is not reachable" in err
    assert "the closest reachable launch is" in err and f"binding limit: {binding}" in err
    assert not (tmp_path / "plan").exists()


def test_closest_launch_is_the_fastest_in_the_asked_direction(nps):
    """-110 deg is reachable on NPS, but only up to ~0.025 m/s (start -120, release 5 deg): the
    closest launch named is that one, in the asked direction, not a faster one elsewhere."""
    with pytest.raises(UnreachableError) as exc:
        P.plan(model_of(nps), P.Target.from_degrees(-110, 0.04))
    words = str(exc.value).split("the closest reachable launch is ")[1].split()
    speed, direction = float(words[0]), float(words[3])
    assert abs(direction - -110) < 0.3 and 0.02 < speed < 0.03
    near = P.plan(model_of(nps), P.Target.from_degrees(-110, 0.97 * speed))
    assert abs(near.errors[1]) <= nps.defaults.plan.direction_tolerance_deg


def test_unreachable_closest_launch_is_reachable(nps):
    """The closest launch the error names can itself be planned (it is on the reachable set's edge)."""
    with pytest.raises(UnreachableError) as exc:
        P.plan(model_of(nps), P.Target.from_degrees(-100, 0.04), start_rad=rad(90))
    words = str(exc.value).split("the closest reachable launch is ")[1].split()
    speed, direction = float(words[0]), float(words[3])
    inward = math.copysign(0.5, math.remainder(direction - -100, 360))  # away from the target, into the set
    near = P.plan(model_of(nps), P.Target.from_degrees(direction + inward, 0.98 * speed), start_rad=rad(90))
    assert near.to_json()["status"] == "ok"


@pytest.mark.parametrize(("args", "says"), [
    (("--speed", -0.1), "--speed -0.1 m/s: the launch speed must be above 0"),
    (("--speed", 0.02, "--start-angle", 100), "--start-angle 100 deg is outside the q4 joint limits"),
])
def test_bad_option_is_exit_2(tmp_path, args, says):
    result = run("plan", NPS, "--direction", 30, *args, "--out", tmp_path / "plan")
    assert result.exit_code == 2 and says in result.stderr
    assert not (tmp_path / "plan").exists()


def test_servo_that_ignores_the_command_rate_fails_verification(nps):
    """The paper's rate loop drives toward its own maximum rate: the planner cannot correct it (exit 4)."""
    with pytest.raises(VerificationError, match=r"missed in the simulator \(rate_loop servo\) .* best miss"):
        P.plan(model_of(nps), P.Target.from_degrees(67, 0.02), start_rad=rad(90), servo=make_servo(nps, "rate_loop"))
    assert VerificationError.exit_code == 4


# fastest_toss: the fastest toss between two angles and the limit that stops it.

def test_fastest_toss_velocity_bound(nps):
    ft = P.fastest_toss(model_of(nps), rad(90), rad(-30))
    assert ft.binding == COMMAND_VELOCITY
    assert ft.release_rate_rad_s == pytest.approx(-nps.command.max_velocity_rad_s, rel=1e-8)
    assert ft.toss_time_s == pytest.approx(make_command(nps, rad(90), rad(-30), ft.release_rate_rad_s).toss.duration)


def test_fastest_toss_run_up_bound(nps):
    """A short run-up: the toss is one monotone ramp to the rate and then the settle cruise at it,
    as every plan's command (the fastest toss is one a plan can fly); a faster rate would leave a
    shorter cruise."""
    start, release = rad(90), rad(75)
    model = model_of(nps)
    ft = P.fastest_toss(model, start, release)
    c, settle = nps.command, settle_time_s(model)
    assert ft.binding == RUN_UP
    assert run_up(abs(ft.release_rate_rad_s), c.max_acceleration_rad_s2, c.max_jerk_rad_s3, settle) \
        == pytest.approx(abs(release - start), rel=1e-6)
    cmd = make_command(nps, start, release, ft.release_rate_rad_s)
    t = np.linspace(0, cmd.release_time_s, 400)
    q = np.array([cmd.at(x)[0] for x in t])
    assert np.all(np.diff(q) <= 1e-12)  # never moves away from the release angle
    cruise = t[t >= cmd.release_time_s - settle * (1 - 1e-6)]
    assert cruise.size > 10
    assert all(cmd.at(x)[1] == pytest.approx(ft.release_rate_rad_s, rel=1e-9) for x in cruise)
    faster = make_command(nps, start, release, 1.05 * ft.release_rate_rad_s)
    tf = np.linspace(0, faster.release_time_s, 2000)
    ramping = [x for x in tf if abs(faster.at(x)[1] - faster.release_rate_rad_s) > 1e-9]
    assert faster.release_time_s - max(ramping) < 0.99 * settle


def test_fastest_toss_brake_bound(ames):
    """Releasing near the joint limit: the command's brake stops right at the limit."""
    ft = P.fastest_toss(model_of(ames), rad(0), rad(85))
    assert ft.binding == BRAKE
    cmd = make_command(ames, rad(0), rad(85), ft.release_rate_rad_s)
    assert cmd.rest_rad == pytest.approx(ames.joints.q4.upper, abs=1e-6)
    assert 0 < ft.peak_torque_frac < 1


def test_fastest_toss_torque_bound(nps):
    """A servo too weak for the command's acceleration: the rate comes down until the torque fits."""
    weak = nps.model_copy(update={"servo": nps.servo.model_copy(update={"stall_torque_n_m": 0.3})})
    ft = P.fastest_toss(model_of(weak), rad(90), rad(0))
    assert ft.binding == TORQUE_SPEED
    assert 0.99 < ft.peak_torque_frac <= 1.0
    assert abs(ft.release_rate_rad_s) < P.fastest_toss(model_of(nps), rad(90), rad(0)).release_rate_rad_s * -1


def test_rate_within_inverts_distance_to_reach():
    for accel, jerk in ((4.0, 40.0), (3.0, 30.0), (1.0, 100.0)):
        for d in (1e-4, 1e-2, 0.3, 2.0):
            assert distance_to_reach(rate_within(d, accel, jerk), accel, jerk) == pytest.approx(d, rel=1e-12)
        np.testing.assert_allclose(rate_within(np.array([1e-2, 0.3]), accel, jerk),
                                   [rate_within(1e-2, accel, jerk), rate_within(0.3, accel, jerk)])
