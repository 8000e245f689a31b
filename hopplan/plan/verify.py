"""The verification loop: fly the command through the servo model, correct the aim by the miss,
then fly the accepted command through the whole servo family.

A plan is accepted once the simulated launch is within the problem's tolerances
([defaults.plan] speed_tolerance_frac, direction_tolerance_deg) on the problem's own servo.
Otherwise the aim moves by the miss and the toss is solved again from the last one, up to
MAX_VERIFICATIONS simulator runs; then VerificationError (exit 4) with the best miss. The
accepted command is then flown by every member of the servo family (`robust.family`); if
the worst member misses by more than family_speed_tolerance_frac or
family_direction_tolerance_deg, the plan is fragile: VerificationError (exit 4) with the
spread, never a plan kept silently.
"""

from __future__ import annotations

import math
import time

import numpy as np

from hopplan.commands import JointCommand
from hopplan.errors import VerificationError
from hopplan.plan.collocation import CollocationError, Solution
from hopplan.plan.result import Plan
from hopplan.plan.robust import FLIGHT_RTOL, fly_family
from hopplan.plan.solve import TossSolver
from hopplan.plan.target import Target, misses
from hopplan.problem import Problem
from hopplan.servo import ServoModel
from hopplan.simulate import launch

MAX_VERIFICATIONS = 6  # simulator runs per plan: the first aim and up to 5 corrections


def verify(solver: TossSolver, target: Target, servo: ServoModel, aim: np.ndarray,
           sol: Solution, cmd: JointCommand, started_s: float) -> Plan:
    """The accepted plan for `target`, from the toss `sol` solved for `aim` [m/s] and its command.

    `started_s` (a `time.perf_counter()` reading) is when planning began, for the total time.
    """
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
            t0 = time.perf_counter()
            robustness = fly_family(model, cmd, target, cmd.gripper_open_s, (servo, rel))
            solver.timings_s["family"] = time.perf_counter() - t0
            if (robustness.worst_speed_frac > d.family_speed_tolerance_frac
                    or robustness.worst_direction_deg > d.family_direction_tolerance_deg):
                raise VerificationError(
                    f"no robust plan for {target.speed_m_s:.4g} m/s toward "
                    f"{math.degrees(target.direction_rad):.2f} deg: on its own {servo.name} servo it "
                    f"hits ({100 * speed_err:+.2f} %, {dir_err:+.2f} deg), but the servo family spreads "
                    f"({robustness.spread()}; tolerance {100 * d.family_speed_tolerance_frac:g} % and "
                    f"{d.family_direction_tolerance_deg:g} deg)")
            solver.timings_s["total"] = time.perf_counter() - started_s
            return Plan(model, target, solver.start_rad is None, sol, cmd, rel, aim.copy(), servo, k,
                        solver.iterations, solver.timings_s, robustness)
        if k == MAX_VERIFICATIONS:
            break
        aim = aim + (tv - v_sim)  # move the aim by the miss and plan again from this toss
        try:
            sol, cmd = solver.solve(aim, sol.sign, sol.guess())
        except CollocationError as exc:
            why = f"; the corrected aim cannot be planned ({exc})"
            raise _missed(target, best, k, problem, servo.name, why) from None
    raise _missed(target, best, MAX_VERIFICATIONS, problem, servo.name, "")


def _missed(target: Target, best: tuple[float, float, float], runs: int, problem: Problem,
            servo_name: str, why: str) -> VerificationError:
    d = problem.defaults.plan
    return VerificationError(
        f"the plan for {target.speed_m_s:.4g} m/s toward {math.degrees(target.direction_rad):.2f} deg "
        f"missed in the simulator ({servo_name} servo) after {runs} run(s): best miss "
        f"{100 * best[0]:+.2f} % of speed (tolerance {100 * d.speed_tolerance_frac:g} %) and "
        f"{best[1]:+.2f} deg of direction (tolerance {d.direction_tolerance_deg:g} deg){why}"
    )
