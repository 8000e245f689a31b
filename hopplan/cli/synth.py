"""Write a synthetic recording: the simulator with concealed effects, mocap noise, a quantised encoder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import ProblemArg, user_errors


@user_errors
def command(
    problem: ProblemArg,
    effect: Annotated[list[str] | None, typer.Option(
        "--effect", help="NAME=PARAMS, e.g. table_tilt=ax:0.002,ay:-0.001 or "
                         "mass_error=vehicle:AB2,mass_kg:10.5 (repeat for several); also an engine's "
                         "imperfection the diagnosis must not name: grasp_compliance=k:2000,c:5.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the measurement noise.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Recording file to write (CSV).")] = Path("out/synth.csv"),
    duration: Annotated[float | None, typer.Option(
        "--duration", help="Length of the run after the rest segment [s].")] = None,
) -> None:
    """Write a synthetic recording: the simulator with concealed effects, mocap noise, a quantised encoder."""
    from hopplan.diagnose.effects import parse
    from hopplan.diagnose.synth import synthesize
    from hopplan.io.output import check_output
    from hopplan.io.recording import write_recording
    from hopplan.problem import load_problem

    check_output(out, "--out")
    prob = load_problem(problem)
    effects = [parse(spec, prob) for spec in effect or []]
    columns, meta = synthesize(prob, effects, seed, duration_s=duration)
    write_recording(out, columns, meta)
    print(f"wrote {out} ({columns['t'].size} samples, {columns['t'][-1]:.2f} s)")
