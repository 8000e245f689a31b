"""Simulate a hop (toss, release, coast) and write trajectory.csv, summary.json and figures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from hopplan.cli.common import AnimateOpt, OutOpt, ProblemArg, deg_opt, finish, out_dir, out_folder, user_errors
from hopplan.servo import servo_names

if TYPE_CHECKING:
    from hopplan.problem import Problem


@user_errors
def command(
    problem: ProblemArg,
    start_angle_deg: Annotated[float | None, typer.Option(
        "--start-angle", help="q4 at rest before the toss [deg].")] = None,
    release_angle_deg: Annotated[float | None, typer.Option("--release-angle", help="q4 at release [deg].")] = None,
    release_rate_deg_s: Annotated[float | None, typer.Option(
        "--release-rate", help="Commanded q4 rate at release [deg/s].")] = None,
    servo: Annotated[str | None, typer.Option(
        "--servo", metavar="NAME",
        help=f"Servo model: {servo_names()} (default: the problem file's).")] = None,
    duration_s: Annotated[float | None, typer.Option("--duration", help="Length of the run [s].")] = None,
    release_time_s: Annotated[float | None, typer.Option(
        "--release-time", help="Release at this time [s] instead of at the release angle.")] = None,
    out: OutOpt = None,
    animate: AnimateOpt = False,
) -> None:
    """Simulate a hop (toss, release, coast) and write trajectory.csv, summary.json and figures."""
    from hopplan.figures import worker

    # Forked before the heavy imports (the worker needs neither Pinocchio nor the problem: io.hopfiles
    # sends it arrays): matplotlib loads there while Pinocchio loads here and the hop flies.
    with worker.started():
        from hopplan.commands import default_command
        from hopplan.io.hopfiles import HOP_ANIMATION, HOP_FILES, write_hop
        from hopplan.model import HopModel
        from hopplan.problem import load_problem
        from hopplan.servo import make_servo
        from hopplan.simulate import simulate

        folder = out_folder(out, "simulate", (*HOP_FILES, HOP_ANIMATION) if animate else HOP_FILES)
        prob = load_problem(problem)
        cmd = default_command(prob, deg_opt(start_angle_deg), deg_opt(release_angle_deg),
                              deg_opt(release_rate_deg_s))
        model = HopModel(prob)
        hop = simulate(model, cmd, servo=make_servo(prob, servo), duration_s=duration_s,
                       release_time_s=release_time_s)
        written = write_hop(model, hop, cmd, out_dir(folder), animate=animate)
        _print(hop.summary(), written, prob)
    finish()

def _print(s: dict, written: list[Path], problem: Problem) -> None:
    a1, a2 = s["ab1"], s["ab2"]
    print(f"released at t = {s['release_time_s']:.3f} s, q4 = {s['release_angle_deg']:.2f} deg, "
          f"rate {s['release_rate_deg_s']:.2f} deg/s ({s['servo']} servo)")
    for name, a in (("AB1", a1), ("AB2", a2)):
        print(f"{name}: {a['speed']:.4f} m/s toward {a['direction_deg']:.2f} deg, spin {a['spin_deg_s']:.2f} deg/s")
    m = s["momentum_check"]
    p = problem.physics  # a tilt and a drag are external forces: then momentum is not conserved
    forces = [name for name, acts in (("tilt", any(p.tilt_m_s2)), ("drag", p.drag_per_s > 0)) if acts]
    change = (f"momentum changed by {m['relative_error']:.1e} (relative) under the [physics] "
              f"{' and '.join(forces)}" if forces else f"momentum conserved to {m['relative_error']:.1e} (relative)")
    print(f"{change}, system CoM moved {m['com_drift_m']:.1e} m")
    print("wrote " + ", ".join(str(p) for p in written))
