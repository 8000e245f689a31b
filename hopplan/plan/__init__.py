"""The planner: the joint motion and release that give AB1 a target launch velocity.

`plan(problem, target)` screens the target on the release map (`release_map`), solves
the toss by direct collocation (`collocation`), makes the Ruckig command and verifies
it in the simulator (`planner`); `files` writes an accepted plan.
"""

from hopplan.plan.planner import FastestToss, Plan, Target, fastest_toss, misses, plan

__all__ = ["FastestToss", "Plan", "Target", "fastest_toss", "misses", "plan"]
