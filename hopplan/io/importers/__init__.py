"""Testbed data into the recording format: Astrobee ROS1 bags, Motive and Vicon CSV exports.

`import_sources` tells the layout from each file's first bytes, reads the
vehicles' tracks with the matching reader and assembles a recording
(importers.common): one clock, body CoMs, the arm's motion plane.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from hopplan.errors import InputError
from hopplan.io.importers.common import assemble
from hopplan.io.importers.tracks import Imported
from hopplan.io.output import check_input
from hopplan.problem import Problem


def layout(path: Path) -> str:
    """'bag', 'motive' or 'vicon'; an InputError naming the file for anything else."""
    from hopplan.io.importers import mocap, rosbag

    check_input(path, "source")
    if path.is_dir():
        raise InputError(f"{path}: is a folder (a ROS2 bag?): hopplan reads ROS1 bags and CSV exports")
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    if rosbag.is_bag(path):
        return "bag"
    kind = mocap.layout(path)
    if kind is None:
        raise InputError(f"{path}: unknown layout: not a ROS1 bag ('#ROSBAG V2.0'), a Motive CSV export "
                         "('Format Version,...') or a Vicon Objects CSV export ('Objects')")
    return kind


def import_sources(paths: Sequence[Path], problem: Problem, *, ab1: str | None = None, ab2: str | None = None,
                   pose_topic: str | None = None, start_angle_rad: float | None = None,
                   release_angle_rad: float | None = None, release_time_s: float | None = None) -> Imported:
    """Read bags or one motion-capture export and assemble the recording (see the readers for the layouts)."""
    from hopplan.io.importers import mocap, rosbag

    paths = [Path(p) for p in paths]
    kinds = {p: layout(p) for p in paths}
    if set(kinds.values()) == {"bag"}:
        tracks = rosbag.read_bags(paths, problem, ab1=ab1, ab2=ab2, pose_topic=pose_topic)
    elif len(paths) == 1:
        if ab1 is None or ab2 is None:
            raise InputError(f"{paths[0]}: name the rigid bodies: --ab1 NAME --ab2 NAME")
        reader = mocap.read_motive if kinds[paths[0]] == "motive" else mocap.read_vicon
        tracks = reader(paths[0], ab1, ab2)
    else:
        raise InputError("give Astrobee bags, or one motion-capture export: "
                         + ", ".join(f"{p} is {k}" for p, k in kinds.items()))
    return assemble(problem, tracks, start_angle_rad=start_angle_rad, release_angle_rad=release_angle_rad,
                    release_time_s=release_time_s)
