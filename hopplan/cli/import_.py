"""Convert testbed data (Astrobee ROS1 bags, Motive or Vicon CSV exports) into a hopplan recording."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import deg_opt, user_errors


@user_errors
def command(
    sources: Annotated[list[Path], typer.Argument(help="Astrobee bags (each robot's set, AB1's first) or one "
                                                  "Motive/Vicon CSV export.", show_default=False)],
    problem: Annotated[Path, typer.Option("--problem", help="Problem file of the vehicles flown (its [tracking] "
                                          "table places the tracked frames on the bodies).")],
    out: Annotated[Path, typer.Option("--out", help="Recording to write (CSV, hopplan-recording v1).")],
    ab1: Annotated[str | None, typer.Option("--ab1", help="AB1's rigid body (mocap) or robot namespace (bags).")]
    = None,
    ab2: Annotated[str | None, typer.Option("--ab2", help="AB2's rigid body (mocap) or robot namespace (bags).")]
    = None,
    pose_topic: Annotated[str | None, typer.Option("--pose-topic", help="Bags: localization topic to read "
                                                   "(default: /loc/pose, else /gnc/ekf).")] = None,
    start_angle_deg: Annotated[float | None, typer.Option("--start-angle", help="Commanded q4 start angle [deg] "
                                                      "(default: from the joint data).")] = None,
    release_angle_deg: Annotated[float | None, typer.Option("--release-angle", help="Commanded q4 release angle "
                                                        "[deg] (default: from the joint data).")] = None,
    release_time_s: Annotated[float | None, typer.Option("--release-time", help="Release time [s] from the "
                                                       "recording's start (default: the gripper command).")]
    = None,
) -> None:
    """Convert testbed data (Astrobee ROS1 bags, Motive or Vicon CSV exports) into a hopplan recording."""
    from hopplan.io.importers import import_sources
    from hopplan.io.output import check_output
    from hopplan.problem import load_problem

    check_output(out, "--out")
    prob = load_problem(problem)
    imported = import_sources(sources, prob, ab1=ab1, ab2=ab2, pose_topic=pose_topic,
                              start_angle_rad=deg_opt(start_angle_deg), release_angle_rad=deg_opt(release_angle_deg),
                              release_time_s=release_time_s)
    imported.write(out)
    for line in imported.summary:
        print(line)
    print(f"wrote {out}")
