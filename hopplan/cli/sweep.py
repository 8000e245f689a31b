"""Sweep release angles: each vehicle's launch per (start, release) pair, as tables and figures."""

from __future__ import annotations

import math
from typing import Annotated

import typer

from hopplan.cli._sweeping import (
    ModeOpt,
    SchedulerOpt,
    WorkersOpt,
    degrees_list,
    degrees_range,
    estimate,
    one_of,
    report_failures,
)
from hopplan.cli.common import OutOpt, ProblemArg, deg_opt, out_dir, out_folder, user_errors
from hopplan.progress import announce, progress_bar
from hopplan.servo import servo_names

SHOWN_ROWS = 20  # print the rows themselves up to this many
SWEEP_FILES = ("sweep.csv", "sweep.md", "launch_speed.png", "launch_direction.png")

StartOpt = Annotated[float | None, typer.Option(
    "--start-angle", help="q4 at rest before the toss [deg] (default: the problem's).")]
StartsOpt = Annotated[str | None, typer.Option(
    "--start-angles", help="Several start angles [deg], e.g. 90,60.")]
ReleasesOpt = Annotated[str | None, typer.Option(
    "--release-angles", help="Release angles [deg], e.g. 60,45,30 (default: the problem's).")]
RangeOpt = Annotated[str | None, typer.Option(
    "--release-range", help="Release angles FROM:TO:STEP [deg], TO included, e.g. 60:30:-15.")]
ServoOpt = Annotated[str | None, typer.Option(
    "--servo", metavar="NAME",
    help=f"--mode servo: servo model, {servo_names()} (default: the problem's).")]
RateOpt = Annotated[float | None, typer.Option(
    "--release-rate", help="--mode servo: commanded q4 rate at release [deg/s] (default: the problem's).")]


@user_errors
def command(
    problem: ProblemArg,
    start_angle_deg: StartOpt = None,
    start_angles: StartsOpt = None,
    release_angles: ReleasesOpt = None,
    release_range: RangeOpt = None,
    mode: ModeOpt = "servo",
    servo: ServoOpt = None,
    release_rate_deg_s: RateOpt = None,
    workers: WorkersOpt = None,
    scheduler: SchedulerOpt = None,
    out: OutOpt = None,
) -> None:
    """Sweep release angles: each vehicle's launch per (start, release) pair, as tables and figures."""
    from hopplan.figures.sweep import direction_plot, speed_plot
    from hopplan.model import HopModel
    from hopplan.problem import load_problem
    from hopplan.sweep import PairFlyer, grid, run_sweep, write_csv, write_markdown

    folder = out_folder(out, "sweep", SWEEP_FILES)
    prob = load_problem(problem)
    d = prob.defaults.simulate
    starts = one_of(("--start-angle", None if start_angle_deg is None else repr(start_angle_deg)),
                    ("--start-angles", start_angles), (degrees_list, degrees_list), d.start_angle_deg)
    releases = one_of(("--release-angles", release_angles), ("--release-range", release_range),
                      (degrees_list, degrees_range), d.release_angle_deg)
    maker = PairFlyer(HopModel(prob), mode, servo, deg_opt(release_rate_deg_s))  # type: ignore[arg-type]
    points = grid(starts, releases)
    run_name = f"sweep {prob.name} ({mode} mode)"
    announce(estimate(maker, points, run_name, workers, scheduler))
    with progress_bar(len(points), run_name) as advance:
        rows = run_sweep(maker, points, workers=workers, scheduler=scheduler, on_row=advance)

    out_dir(folder)
    sa = ", ".join(f"{math.degrees(s):g}" for s in starts)
    what = f"{prob.name}: SA {sa} deg, {mode} mode"
    paths = [folder / name for name in SWEEP_FILES]
    write_csv(rows, paths[0])
    write_markdown(rows, paths[1], title=f"Launch per release angle, {what}",
                   notes=[f"Problem file: {prob.label}.", maker.describe()])
    speed_plot(rows, paths[2], title=f"Launch speed vs release angle, {what}")
    direction_plot(rows, paths[3], title=f"Launch direction per release angle, {what}")
    if len(rows) <= SHOWN_ROWS:
        for row in rows:
            c = row.columns()
            head = f"SA {c['start_angle_deg']:g} deg, RA {c['release_angle_deg']:g} deg:"
            if not row.ok:
                print(f"{head} {row.status}")
                continue
            print(f"{head} AB1 {c['ab1_speed']:.4f} m/s toward {c['ab1_direction_deg']:.2f} deg, "
                  f"AB2 {c['ab2_speed']:.4f} m/s toward {c['ab2_direction_deg']:.2f} deg, "
                  f"toss {c['toss_time_s']:.3f} s")
    report_failures(rows, print)
    print("wrote " + ", ".join(str(p) for p in paths))
