"""Export the problem's chain in a standard format: a URDF of the four links and three joints, or MJCF."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import ProblemArg, user_errors


@user_errors
def command(
    problem: ProblemArg,
    urdf: Annotated[Path | None, typer.Option("--urdf", help=(
        "Write the chain as a URDF to this file: L1 on a planar root joint 'root' from a link 'world' "
        "(floats in pin.buildModelFromUrdf(FILE), no root joint argument, and in "
        "mujoco.MjModel.from_xml_path(FILE)); izz from the problem file, ixx = iyy = izz; "
        "effort/velocity limits the servo's stall torque and no-load speed (q5, q6: the same "
        "rating, see the file's comments)."))] = None,
    mjcf: Annotated[Path | None, typer.Option("--mjcf", help=(
        "Write the hop as an MJCF model to this file: two free planar vehicles, the grasp a weld "
        "(mujoco.MjModel.from_xml_path(FILE)); needs no MuJoCo to write."))] = None,
) -> None:
    """Export the problem's chain in a standard format: a URDF of the four links and three joints, or MJCF."""
    from hopplan.errors import InputError
    from hopplan.io.output import check_output
    from hopplan.problem import load_problem

    if urdf is None and mjcf is None:
        raise InputError("give --urdf FILE or --mjcf FILE (or both)")
    for path, option in ((urdf, "--urdf"), (mjcf, "--mjcf")):
        if path is not None:
            check_output(path, option)
    if urdf is not None and mjcf is not None and urdf.resolve() == mjcf.resolve():
        raise InputError(f"--urdf and --mjcf are the same file {urdf}")
    from hopplan.model import HopModel

    prob = load_problem(problem)
    model = HopModel(prob)
    if urdf is not None:
        from hopplan.io.urdf import write_urdf

        path = write_urdf(model, urdf)
        print(f"wrote {path} ({prob.name}: links L1..L4 on planar root 'root', revolute joints q4, q5, q6; "
              "load with pinocchio.buildModelFromUrdf(path) or mujoco.MjModel.from_xml_path(path))")
    if mjcf is not None:
        from hopplan.io.mjcf import write_mjcf

        path = write_mjcf(model, mjcf)
        print(f"wrote {path} ({prob.name}: AB1 = L1 + L2 on q4, AB2 = L4 + L3 on q6, the grasp the weld 'grasp'; "
              "load with mujoco.MjModel.from_xml_path(path), keyframe 'start')")
