"""Plan a hop toward a launch velocity or a table point, verify it in the simulator, and write plan.json and
commands.csv."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import AnimateOpt, OutOpt, ProblemArg, deg_opt, finish, out_dir, out_folder, user_errors
from hopplan.errors import InputError


@user_errors
def command(
    problem: ProblemArg,
    direction_deg: Annotated[float | None, typer.Option(
        "--direction", help="AB1 launch direction, CCW from table x [deg].")] = None,
    speed_m_s: Annotated[float | None, typer.Option(
        "--speed", help="AB1 launch speed [m/s] (with --to: optional, default the earliest arrival).")] = None,
    to: Annotated[str | None, typer.Option(
        "--to", help="Instead of a launch: the table point X,Y [m] AB1's CoM must pass within 1 cm of.")] = None,
    within_s: Annotated[float | None, typer.Option(
        "--within", help="With --to: pass the point by this time after the toss starts [s].")] = None,
    start_angle_deg: Annotated[float | None, typer.Option(
        "--start-angle", help="q4 at rest before the toss [deg] (default: the planner chooses it).")] = None,
    out: OutOpt = None,
    animate: AnimateOpt = False,
) -> None:
    """Plan a hop toward a launch velocity or a table point, verify it, write plan.json and commands.csv."""
    from hopplan.figures import worker

    _check_options(direction_deg, speed_m_s, to, within_s)
    # Forked before the heavy imports (the worker needs neither Pinocchio nor the problem: io.hopfiles
    # sends it arrays): matplotlib loads there while Pinocchio and CasADi load here and the plan is made.
    with worker.started():
        from hopplan.io.hopfiles import HOP_ANIMATION
        from hopplan.model import HopModel
        from hopplan.plan import Target, compiled, plan
        from hopplan.plan.files import PLAN_FILES, write_plan
        from hopplan.plan.place import Place, plan_to
        from hopplan.problem import load_problem

        place = None if to is None else Place.parse(to, within_s)
        folder = out_folder(out, "plan", (*PLAN_FILES, HOP_ANIMATION) if animate else PLAN_FILES)
        model = HopModel(load_problem(problem))
        if place is None:
            result = plan(model, Target.from_degrees(direction_deg, speed_m_s), start_rad=deg_opt(start_angle_deg))
        else:
            result = plan_to(model, place, speed_m_s=speed_m_s, start_rad=deg_opt(start_angle_deg))
        written = write_plan(result, out_dir(folder), animate=animate)
        _print(result.to_json(), written)
    compiled.compile_missed()  # the next plan of this problem loads its solver compiled (plan.compiled)
    finish()


def _check_options(direction_deg: float | None, speed_m_s: float | None, to: str | None,
                   within_s: float | None) -> None:
    """A launch (--direction and --speed) or a place (--to, maybe --speed and --within), not both."""
    if to is not None and direction_deg is not None:
        raise InputError("give --direction and --speed (a launch) or --to X,Y (a place), not both")
    if to is None and (direction_deg is None or speed_m_s is None):
        raise InputError("give --direction and --speed (a launch), or --to X,Y (a place)")
    if to is None and within_s is not None:
        raise InputError("--within needs --to X,Y: it is when the place must be passed")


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
    if "to" in j:
        to = j["to"]
        by = "" if to["within_s"] is None else f" (within {to['within_s']:g} s)"
        print(f"to: AB1's CoM passes ({to['x']:g}, {to['y']:g}) m at {1e3 * to['miss_m']:.2f} mm, t = "
              f"{to['arrival_time_s']:.2f} s{by}; tolerance {1e3 * to['tolerance_m']:g} mm; servo family worst "
              f"{1e3 * to['worst_family_miss_m']:.2f} mm; {to['aims']} launch(es) planned")
    s = j["solver"]
    print(f"solver: {s['iterations']} IPOPT iterations, {s['verifications']} simulator run(s), "
          f"{s['timings_s']['total']:.3f} s")
    print("wrote " + ", ".join(str(p) for p in written))
