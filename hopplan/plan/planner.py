"""Planning a hop: the joint motion and release that give AB1 a target launch velocity.

`plan(model, target)` runs the steps of the package: it screens the target on the
release map for its starting points (`seeds`), solves the toss by direct collocation and
makes the Ruckig command the servo gets (`solve`), and flies that command through the
problem's servo model until the launch is within the tolerance (`verify`). A plan is
returned only once it passed; otherwise UnreachableError (exit 3) or VerificationError
(exit 4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hopplan.commands import JointCommand
from hopplan.errors import UnreachableError
from hopplan.model import HopModel
from hopplan.plan.collocation import CollocationError, Guess, Solution
from hopplan.plan.result import Plan
from hopplan.plan.seeds import no_plan, seeds
from hopplan.plan.solve import TossSolver
from hopplan.plan.target import Target
from hopplan.plan.verify import verify
from hopplan.servo import ServoModel, make_servo


@dataclass(frozen=True, eq=False)
class _Start:
    """Where the solves begin: the first aim [m/s], the seeds to try in turn, and the error to
    raise if no seed solves (None: find the edge)."""

    aim: np.ndarray
    seeds: list[tuple[float, Guess]]
    beyond: UnreachableError | None


def plan(
    model: HopModel,
    target: Target,
    *,
    start_rad: float | None = None,
    warm: Plan | None = None,
    servo: ServoModel | None = None,
) -> Plan:
    """Plan and verify a toss that launches AB1 at `target`; see the module docstring.

    `start_rad` fixes the start angle (else the planner chooses it). `warm`, a plan for a
    nearby target with the same start mode, seeds the solve and the correction. `servo`
    replaces the problem's own servo model in the verification.
    """
    started = time.perf_counter()
    if start_rad is not None:
        model.problem.check_q4(start_rad, "--start-angle")
    servo = servo or make_servo(model.problem)
    solver = TossSolver(model, start_rad)
    if warm is not None and warm.start_chosen == (start_rad is None):
        start = _from_neighbour(target, warm)
    else:
        start = _from_map(model, target, start_rad)
    found = _first_solution(solver, start)
    if found is None:
        if warm is not None:  # the neighbour's seed did not carry over: start afresh
            return plan(model, target, start_rad=start_rad, servo=servo)
        raise start.beyond or no_plan(model, target, start_rad, start.seeds)
    return verify(solver, target, servo, start.aim, *found, started)


def _from_neighbour(target: Target, warm: Plan) -> _Start:
    """Start from a neighbour's toss, with its correction of the aim."""
    return _Start(target.velocity + warm.correction, [(warm.solution.sign, warm.solution.guess())], None)


def _from_map(model: HopModel, target: Target, start_rad: float | None) -> _Start:
    """Start from the release map's seeds, aiming at the target itself."""
    found, beyond = seeds(model, target, start_rad)
    return _Start(target.velocity.copy(), found, beyond)


def _first_solution(solver: TossSolver, start: _Start) -> tuple[Solution, JointCommand] | None:
    """The first seed's toss and command that IPOPT solves for the start's aim; None if none does."""
    for sign, guess in start.seeds:
        try:
            return solver.solve(start.aim, sign, guess)
        except CollocationError:
            continue
    return None
