"""The files a simulated hop is written as: trajectory.csv, summary.json and its figures."""

from __future__ import annotations

import math
from pathlib import Path

from hopplan.commands import JointCommand
from hopplan.figures.hop import Shapes, ghost_plot, ghosts, joint_plot, momentum_plot
from hopplan.figures.worker import drawing
from hopplan.io.output import write_json
from hopplan.io.recording import write_recording
from hopplan.model import HopModel
from hopplan.problem import Problem
from hopplan.results import Hop, link_momenta

HOP_FILES = ("trajectory.csv", "summary.json", "ghost.png", "momentum.png", "joint.png")
HOP_ANIMATION = "hop.gif"  # with animate=True


def hop_meta(problem: Problem, hop: Hop, command: JointCommand, source: str) -> dict[str, object]:
    """Recording metadata for a simulated hop (docs/recordings.md keys)."""
    return {
        "problem": problem.name,
        "start_angle_deg": f"{math.degrees(command.start_rad):.6g}",
        "release_angle_deg": f"{math.degrees(command.release_rad):.6g}",
        "release_time": f"{hop.release.time_s:.6f}",
        "source": source,
    }


def write_hop(model: HopModel, hop: Hop, command: JointCommand, out: Path, *,
              animate: bool = False, name: str = "simulate", title: str | None = None,
              joint_series: dict[str, dict] | None = None,
              place_xy: tuple[float, float] | None = None) -> list[Path]:
    """Write the trajectory (recording format), the summary and the figures of `model`'s hop; return the paths.

    `joint_series` adds labelled q4 series (e.g. the planned toss) to the joint figure; `place_xy`
    [m] marks a plan's target point on the ghost figure.
    """
    problem = model.problem
    title = title or (f"{problem.name}: SA {math.degrees(command.start_rad):.0f} deg to RA "
                      f"{math.degrees(command.release_rad):.0f} deg, {hop.servo} servo")
    paths = [out / name for name in HOP_FILES]
    c = hop.columns
    calls = [  # what the figures need of the model, computed here: the worker has no Pinocchio
        (ghost_plot, (Shapes.of(model), ghosts(model, c), c, paths[2]),
         {"title": f"Hop: {title}", "release_time_s": hop.release.time_s, "place_xy": place_xy}),
        (momentum_plot, (c["t"], link_momenta(model, c), paths[3]), {"title": f"Momentum: {title}"}),
        (joint_plot, ({**(joint_series or {}),
                       "commanded": {"t": c["t"], "q4": c["q4_cmd"], "q4dot": c["q4dot_cmd"]},
                       "simulated": {"t": c["t"], "q4": c["q4"], "q4dot": c["q4dot"], "tau4": c["tau4"]}},
                      paths[4]),
         {"title": f"Proximal joint q4: {title}", "release_time_s": hop.release.time_s,
          "until_s": min(float(c["t"][-1]), 1.5 * command.end_time_s + 0.5)}),
    ]
    with drawing(calls):  # in the figure worker, if the command started one, while the CSV is written
        write_recording(paths[0], c, hop_meta(problem, hop, command, f"hopplan {name} ({hop.servo} servo)"))
        write_json(paths[1], {"problem": problem.name, **hop.summary()})
    if animate:
        from hopplan.figures.animate import animate_hop

        paths.append(animate_hop(model, hop.columns, out / HOP_ANIMATION, title=title,
                                 release_time_s=hop.release.time_s))
    return paths
