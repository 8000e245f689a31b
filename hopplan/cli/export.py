"""Export the problem's chain in a standard format: a URDF of the four links and three joints."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import ProblemArg, user_errors


@user_errors
def command(
    problem: ProblemArg,
    urdf: Annotated[Path, typer.Option("--urdf", help=(
        "Write the chain as a URDF to this file (the planar root is left to the loader: "
        "pin.buildModelFromUrdf(FILE, pin.JointModelPlanar())."))],
) -> None:
    """Export the problem's chain in a standard format: a URDF of the four links and three joints."""
    from hopplan.io.output import check_output
    from hopplan.io.urdf import write_urdf
    from hopplan.problem import load_problem

    check_output(urdf, "--urdf")
    prob = load_problem(problem)
    path = write_urdf(prob, urdf)
    print(f"wrote {path} ({prob.name}: links L1..L4, revolute joints q4, q5, q6; load with "
          "pinocchio.buildModelFromUrdf(path, pinocchio.JointModelPlanar()))")
