"""The verification loop: fly the command through the servo model, correct the aim by the miss,
then fly the accepted command through the whole servo family.

A plan is accepted once the simulated launch is within the problem's tolerances
([defaults.plan] speed_tolerance_frac, direction_tolerance_deg) on the problem's own servo.
Otherwise the aim moves by the miss and the toss is solved again from the last one, up to
MAX_VERIFICATIONS simulator runs; then VerificationError (exit 4) with the best miss. The
accepted command is then flown by every member of the servo family (`robust.family`).

Where the worst member misses by more than ROBUST_MARGIN of family_speed_tolerance_frac or
family_direction_tolerance_deg, the softest loop has not settled in the cruise: the ramp's
transient is large next to a slow release rate, so that 3 time constants leave a per cent or
more. The cruise is then lengthened by the time the softest loop needs to bring that miss down
to SETTLE_AIM of its tolerance (its decay rate, `robust.slowest_decay_rate`), and the toss is
planned and verified again, up to CRUISE_EXTENSIONS times, while each lengthening shrinks the
miss (a miss it leaves, TRANSIENT_DROP or more, is no transient: a PD loop's steady lag in the
cruise, where the stack's inertia changes along q4, scales as 1 / gain and stays); of the plans
whose family is within the tolerance, the one with the smallest spread is kept. If none is (the family spreads past
its tolerance and no toss holds a long enough cruise), the plan is fragile: VerificationError
(exit 4) with the spread, never a plan kept silently.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hopplan.commands import JointCommand
from hopplan.errors import VerificationError
from hopplan.plan.collocation import CollocationError, Solution
from hopplan.plan.result import Plan
from hopplan.plan.robust import FLIGHT_RTOL, Robustness, fly_family, slowest_decay_rate
from hopplan.plan.solve import TossSolver
from hopplan.plan.target import Target, misses
from hopplan.problem import PlanDefaults, Problem
from hopplan.results import Release
from hopplan.servo import ServoModel
from hopplan.simulate import launch

MAX_VERIFICATIONS = 6  # simulator runs per own-servo check: the first aim and up to 5 corrections
CRUISE_EXTENSIONS = 3  # times the cruise may be lengthened for a family that has not settled
ROBUST_MARGIN = 1 / 3  # a family whose worst miss is within this fraction of its tolerance is settled
SETTLE_AIM = ROBUST_MARGIN / 2  # a lengthened cruise aims the worst miss at this fraction
TRANSIENT_DROP = 0.7  # a lengthened cruise that leaves more than this of the miss stops the lengthening


def verify(solver: TossSolver, target: Target, servo: ServoModel, aim: np.ndarray,
           sol: Solution, cmd: JointCommand, started_s: float) -> Plan:
    """The accepted plan for `target`, from the toss `sol` solved for `aim` [m/s] and its command.

    `started_s` (a `time.perf_counter()` reading) is when planning began, for the total time.
    """
    model = solver.model
    d = model.problem.defaults.plan
    runs, kept, why, previous = 0, None, "", math.inf
    for extension in range(CRUISE_EXTENSIONS + 1):
        try:
            sol, cmd, aim, rel, k = _own_servo(solver, target, servo, aim, sol, cmd)
        except VerificationError:
            if kept is None:
                raise
            break  # the longer cruise misses on the own servo: keep the plan that hit
        runs += k
        t0 = time.perf_counter()
        robustness = fly_family(model, cmd, target, cmd.gripper_open_s, solver.settle_s, (servo, rel))
        solver.timings_s["family"] += time.perf_counter() - t0
        score = robustness.score(d.family_speed_tolerance_frac, d.family_direction_tolerance_deg)
        if score <= 1.0 and (kept is None or score < kept[0]):
            kept = (score, sol, cmd, rel, aim.copy(), robustness)
        elif kept is None:
            fragile = (rel, robustness)
        if score <= ROBUST_MARGIN or extension == CRUISE_EXTENSIONS or score > TRANSIENT_DROP * previous:
            # settled, out of tries, or a miss that a longer cruise does not shrink: not a transient
            # (a PD's steady lag in the cruise, which scales as 1 / gain and the family check bounds)
            why = f" with the cruise lengthened to {solver.settle_s:.2f} s" if extension else ""
            break
        previous = score
        longer = _longer_cruise(solver, aim, sol, score)
        if longer is None:
            why = " and no toss holds a longer cruise"
            break
        sol, cmd = longer
    if kept is None:
        raise _fragile(target, servo, *fragile, d, why)
    _, sol, cmd, rel, aim, robustness = kept
    solver.timings_s["total"] = time.perf_counter() - started_s
    return Plan(model, target, solver.start_rad is None, sol, cmd, rel, aim, servo, runs, solver.iterations,
                solver.timings_s, robustness)


def _longer_cruise(solver: TossSolver, aim: np.ndarray, sol: Solution,
                   score: float) -> tuple[Solution, JointCommand] | None:
    """The toss re-solved from `sol` with a longer settle cruise (`solver.settle_s` lengthened):
    the softest loop's miss (`score`, a fraction of its tolerance) decays as exp(-rate t), so
    the cruise grows by the time it needs to reach SETTLE_AIM, else ROBUST_MARGIN, else the
    tolerance itself, the first that a toss holds; None if none does (settle_s unchanged)."""
    base, rate = solver.settle_s, slowest_decay_rate(solver.model)
    for goal in (SETTLE_AIM, ROBUST_MARGIN, 1.0):
        if score <= goal:
            break
        solver.settle_s = base + math.log(score / goal) / rate
        try:
            return solver.solve(aim, sol.sign, sol.guess())
        except CollocationError:
            continue
    solver.settle_s = base
    return None


def _own_servo(solver: TossSolver, target: Target, servo: ServoModel, aim: np.ndarray, sol: Solution,
               cmd: JointCommand) -> tuple[Solution, JointCommand, np.ndarray, Release, int]:
    """Fly the command on the problem's own servo, moving the aim by the miss until the launch is
    within the tolerance: (toss, command, aim, flight, simulator runs). VerificationError if not."""
    model = solver.model
    problem, d = model.problem, model.problem.defaults.plan
    tv = target.velocity
    best = None
    for k in range(1, MAX_VERIFICATIONS + 1):
        t0 = time.perf_counter()
        rel = launch(model, cmd, servo=servo, release_time_s=cmd.gripper_open_s, rtol=FLIGHT_RTOL)
        solver.timings_s["verify"] += time.perf_counter() - t0
        v_sim = np.array(rel.ab1.velocity_m_s)
        speed_err, dir_err = misses(target, v_sim)
        score = max(abs(speed_err) / d.speed_tolerance_frac, abs(dir_err) / d.direction_tolerance_deg)
        if best is None or score < best[2]:
            best = (speed_err, dir_err, score)
        if score <= 1.0:
            return sol, cmd, aim, rel, k
        if k == MAX_VERIFICATIONS:
            break
        aim = aim + (tv - v_sim)  # move the aim by the miss and plan again from this toss
        try:
            sol, cmd = solver.solve(aim, sol.sign, sol.guess())
        except CollocationError as exc:
            why = f"; the corrected aim cannot be planned ({exc})"
            raise _missed(target, best, k, problem, servo.name, why) from None
    raise _missed(target, best, MAX_VERIFICATIONS, problem, servo.name, "")


def _fragile(target: Target, servo: ServoModel, rel: Release, robustness: Robustness, d: PlanDefaults,
             why: str) -> VerificationError:
    speed_err, dir_err = misses(target, np.array(rel.ab1.velocity_m_s))
    return VerificationError(
        f"no robust plan for {target.speed_m_s:.4g} m/s toward "
        f"{math.degrees(target.direction_rad):.2f} deg: on its own {servo.name} servo it "
        f"hits ({100 * speed_err:+.2f} %, {dir_err:+.2f} deg), but the servo family spreads{why} "
        f"({robustness.spread()}; tolerance {100 * d.family_speed_tolerance_frac:g} % and "
        f"{d.family_direction_tolerance_deg:g} deg)")


def _missed(target: Target, best: tuple[float, float, float], runs: int, problem: Problem,
            servo_name: str, why: str) -> VerificationError:
    d = problem.defaults.plan
    return VerificationError(
        f"the plan for {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg "
        f"missed in the simulator ({servo_name} servo) after {runs} run(s): best miss "
        f"{100 * best[0]:+.2f} % of speed (tolerance {100 * d.speed_tolerance_frac:g} %) and "
        f"{best[1]:+.2f} deg of direction (tolerance {d.direction_tolerance_deg:g} deg){why}"
    )
