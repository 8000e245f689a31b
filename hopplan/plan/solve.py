"""One solve of the toss and the Ruckig command made from it, timed for the plan's report.

The collocation decides the command's parameters: the start angle, the release angle and the
release rate. The command flown is Ruckig's time-optimal toss between them with the release
rate as its velocity limit: a jerk-limited ramp to the rate, then a cruise at the rate until
the release (the collocation keeps room for the ramp and the settle cruise,
`limits.run_up`), then the brake. At zero momentum with only q4 moving, the launch depends
on those three values only, not on the path between them (docs/physics.md), so the
command launches at the collocation's launch.
"""

from __future__ import annotations

import time

import numpy as np

from hopplan.commands import JointCommand, make_command
from hopplan.limits import rate_cap
from hopplan.model import HopModel
from hopplan.plan.collocation import Guess, Solution, toss_problem
from hopplan.problem import Problem


def command_for(problem: Problem, sol: Solution, start_rad: float | None) -> JointCommand:
    """The Ruckig command for a solved toss (a fixed start exactly; the rest clipped onto the
    limits, which IPOPT meets to its tolerance): ramp to the release rate, cruise, release, brake,
    with the gripper's open command on a sample of commands.csv (`make_command`'s open_on_grid)."""
    q4 = problem.joints.q4
    cap, _ = rate_cap(problem)
    start, release = (float(np.clip(a, q4.lower, q4.upper)) for a in (sol.start_rad, sol.release_rad))
    if start_rad is not None:
        start = start_rad
    rate = float(np.clip(sol.release_rate_rad_s, -cap, cap))
    return make_command(problem, start, release, rate, open_on_grid=True)


class TossSolver:
    """Solves the toss of one problem and start mode for an aim and makes its command,
    adding up the IPOPT iterations and the time spent solving and making commands.
    `settle_s` is the cruise the run-up holds before the release (the verification may
    lengthen it, `verify`)."""

    def __init__(self, model: HopModel, start_rad: float | None) -> None:
        self.model, self.start_rad = model, start_rad
        self.toss = toss_problem(model, start_rad is None)
        self.settle_s = self.toss.settle_s
        self.timings_s = {"solve": 0.0, "command": 0.0, "verify": 0.0, "family": 0.0}
        self.iterations = 0

    def solve(self, aim: np.ndarray, sign: float, guess: Guess) -> tuple[Solution, JointCommand]:
        """Solve for AB1 launch velocity `aim` [m/s] and make the command. Raises
        CollocationError where IPOPT finds no toss."""
        t0 = time.perf_counter()
        sol = self.toss.solve(aim, sign, guess, self.start_rad, settle_s=self.settle_s)
        self.iterations += sol.iterations
        t1 = time.perf_counter()
        cmd = command_for(self.model.problem, sol, self.start_rad)
        self.timings_s["solve"] += t1 - t0
        self.timings_s["command"] += time.perf_counter() - t1
        return sol, cmd
