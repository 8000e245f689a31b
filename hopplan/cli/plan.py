"""Plan a hop toward a launch velocity, verify it in the simulator, and write plan.json and commands.csv."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import AnimateOpt, OutOpt, ProblemArg, deg_opt, out_dir, out_folder, user_errors


@user_errors
def command(
    problem: ProblemArg,
    direction_deg: Annotated[float, typer.Option("--direction", help="AB1 launch direction, CCW from table x [deg].")],
    speed_m_s: Annotated[float, typer.Option("--speed", help="AB1 launch speed [m/s].")],
    start_angle_deg: Annotated[float | None, typer.Option(
        "--start-angle", help="q4 at rest before the toss [deg] (default: the planner chooses it).")] = None,
    out: OutOpt = None,
    animate: AnimateOpt = False,
) -> None:
    """Plan a hop toward a launch velocity, verify it in the simulator, and write plan.json and commands.csv."""
    from hopplan.figures import worker
    from hopplan.io.hopfiles import HOP_ANIMATION
    from hopplan.model import HopModel
    from hopplan.problem import load_problem

    # Forked once numpy, pydantic and Pinocchio are loaded (shared, not loaded twice): matplotlib loads
    # in the figure worker while CasADi and scipy load here and the plan is made.
    with worker.started():
        from hopplan.plan import Target, plan
        from hopplan.plan.files import PLAN_FILES, write_plan

        folder = out_folder(out, "plan", (*PLAN_FILES, HOP_ANIMATION) if animate else PLAN_FILES)
        prob = load_problem(problem)
        result = plan(HopModel(prob), Target.from_degrees(direction_deg, speed_m_s), start_rad=deg_opt(start_angle_deg))
        written = write_plan(result, out_dir(folder), animate=animate)
        _print(result.to_json(), written)

def _print(j: dict, written: list[Path]) -> None:
    v, e = j["verified"], j["errors"]
    chosen = " (chosen)" if j["start_angle_chosen"] else ""
    print(f"plan: start {j['start_angle_deg']:.2f} deg{chosen}, release {j['release_angle_deg']:.2f} deg at "
          f"{j['release_rate_deg_s']:.2f} deg/s at t = {j['release_time_s']:.3f} s (gripper open command at "
          f"{j['gripper']['open_time_s']:.3f} s)")
    print(f"verified ({j['servo']} servo): AB1 {v['ab1_speed']:.4f} m/s toward {v['ab1_direction_deg']:.2f} deg "
          f"(errors {100 * e['speed_frac']:+.2f} % and {e['direction_deg']:+.2f} deg; tolerance "
          f"{100 * e['speed_tolerance_frac']:g} % and {e['direction_tolerance_deg']:g} deg), "
          f"spin {v['ab1_spin_deg_s']:.2f} deg/s; AB2 {v['ab2_speed']:.4f} m/s toward {v['ab2_direction_deg']:.2f} deg")
    s = j["solver"]
    print(f"solver: {s['iterations']} IPOPT iterations, {s['verifications']} simulator run(s), "
          f"{s['timings_s']['total']:.3f} s")
    print("wrote " + ", ".join(str(p) for p in written))
