"""The planner: the joint motion and release that give AB1 a target launch velocity.

`plan(problem, target)` (`planner`) screens the target on the release map for starting
points (`release_map`, `seeds`), solves the toss by direct collocation and makes its
Ruckig command (`collocation`, `solve`), and verifies it in the simulator (`verify`); the
accepted `Plan` (`result`) is written by `files`. `fastest_toss` (`fastest`) answers how
fast a toss between two angles can be; `Target` (`target`) is the launch aimed at.
"""

from hopplan.plan.fastest import FastestToss, fastest_toss
from hopplan.plan.planner import plan
from hopplan.plan.result import Plan
from hopplan.plan.target import Target, misses

__all__ = ["FastestToss", "Plan", "Target", "fastest_toss", "misses", "plan"]
