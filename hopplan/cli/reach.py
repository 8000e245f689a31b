"""The reachable set: launch directions and speeds over every start and release angle in the q4 limits."""

from __future__ import annotations

import math
from typing import Annotated

import typer

from hopplan.cli._sweeping import (
    ModeOpt,
    SchedulerOpt,
    WorkersOpt,
    estimate,
    report_failures,
)
from hopplan.cli.common import OutOpt, ProblemArg, out_dir, out_folder, user_errors
from hopplan.progress import announce, progress_bar

DEFAULT_STEP_DEG = 10.0  # 22 angles across a 210 deg joint range: 462 pairs
DEFAULT_SECTOR_DEG = 5.0

StepOpt = Annotated[float, typer.Option(
    "--step", help="Grid spacing of the start and release angles across the q4 joint limits [deg].")]
SectorOpt = Annotated[float, typer.Option(
    "--sector", help="Width of the launch-direction sectors the envelope keeps the fastest pair of [deg].")]


@user_errors
def command(
    problem: ProblemArg,
    mode: ModeOpt = "max",
    step_deg: StepOpt = DEFAULT_STEP_DEG,
    sector_deg: SectorOpt = DEFAULT_SECTOR_DEG,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    out: OutOpt = None,
) -> None:
    """The reachable set: launch directions and speeds over every start and release angle in the q4 limits."""
    from hopplan.model import HopModel
    from hopplan.problem import load_problem
    from hopplan.reach import REACH_FILES, reach_points, reachable_set, summary_lines, write_reach
    from hopplan.sweep import PairFlyer

    folder = out_folder(out, "reach", REACH_FILES)
    prob = load_problem(problem)
    maker = PairFlyer(HopModel(prob), mode)  # type: ignore[arg-type]
    points = reach_points(maker.model, math.radians(step_deg))
    what = f"reach {prob.name} ({mode} mode)"
    announce(estimate(maker, points, what, workers, scheduler))
    with progress_bar(len(points), what) as advance:
        reach = reachable_set(maker, math.radians(step_deg), math.radians(sector_deg), workers=workers,
                              scheduler=scheduler, on_row=advance)
    paths = write_reach(reach, maker, out_dir(folder), step_deg=step_deg, sector_deg=sector_deg)
    for line in summary_lines(reach):
        print(line)
    report_failures(reach.rows, print)
    print("wrote " + ", ".join(str(p) for p in paths))
