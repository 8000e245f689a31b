"""One solve of the toss and the Ruckig command made from it, timed for the plan's report."""

from __future__ import annotations

import time

import numpy as np

from hopplan.commands import JointCommand, make_command
from hopplan.limits import rate_cap
from hopplan.model import HopModel
from hopplan.plan.collocation import Guess, Solution, toss_problem
from hopplan.problem import Problem

TOSS_TIME_MATCH_S = 1e-3  # a command this much longer than the plan gets the plan re-solved


def command_for(problem: Problem, sol: Solution, start_rad: float | None) -> JointCommand:
    """The Ruckig command for a solved toss (a fixed start exactly; the rest clipped onto the
    limits, which IPOPT meets to its tolerance)."""
    q4 = problem.joints.q4
    cap, _ = rate_cap(problem)
    start, release = (float(np.clip(a, q4.lower, q4.upper)) for a in (sol.start_rad, sol.release_rad))
    if start_rad is not None:
        start = start_rad
    rate = float(np.clip(sol.release_rate_rad_s, -cap, cap))
    return make_command(problem, start, release, rate, toss_time_s=sol.toss_time_s)


class TossSolver:
    """Solves the toss of one problem and start mode for an aim and makes its command,
    adding up the IPOPT iterations and the time spent solving and making commands."""

    def __init__(self, model: HopModel, start_rad: float | None) -> None:
        self.model, self.start_rad = model, start_rad
        self.toss = toss_problem(model, start_rad is None)
        self.timings_s = {"solve": 0.0, "command": 0.0, "verify": 0.0}
        self.iterations = 0

    def solve(self, aim: np.ndarray, sign: float, guess: Guess,
              toss_time_s: float | None) -> tuple[Solution, JointCommand]:
        """Solve for AB1 launch velocity `aim` [m/s] (at `toss_time_s` where given) and make the
        command. Ruckig may only find a toss longer than planned (its profiles cannot take every
        duration); then the toss is planned again at the command's duration, so that plan and
        command are one motion. Raises CollocationError where IPOPT finds no toss."""
        start_rad, tp = self.start_rad, self.toss
        t0 = time.perf_counter()
        sol = tp.solve(aim, sign, guess, start_rad, toss_time_s=toss_time_s)
        self.iterations += sol.iterations
        t1 = time.perf_counter()
        cmd = command_for(self.model.problem, sol, start_rad)
        t2 = time.perf_counter()
        if cmd.release_time_s > sol.toss_time_s + TOSS_TIME_MATCH_S:
            sol = tp.solve(aim, sign, sol.guess(), start_rad, toss_time_s=cmd.release_time_s)
            self.iterations += sol.iterations
            t3 = time.perf_counter()
            cmd = command_for(self.model.problem, sol, start_rad)
            t1, t2 = t1 + (t3 - t2), time.perf_counter()
        self.timings_s["solve"] += t1 - t0
        self.timings_s["command"] += t2 - t1
        return sol, cmd
