"""Write a synthetic recording: the simulator with concealed effects, mocap noise, a quantised encoder."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import ProblemArg, user_errors

ENGINES = ("hopplan", "mujoco")


@user_errors
def command(
    problem: ProblemArg,
    effect: Annotated[list[str] | None, typer.Option(
        "--effect", metavar="NAME=PARAMS", help="NAME=PARAMS, e.g. table_tilt=ax:0.002,ay:-0.001 or "
                         "mass_error=vehicle:AB2,mass_kg:10.5 (repeat for several); also an engine's "
                         "imperfection the diagnosis must not name: grasp_compliance=k:2000,c:5 (hopplan), "
                         "servo_gains=kp:120,kd:6 (mujoco).")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the measurement noise.")] = 0,
    out: Annotated[Path, typer.Option("--out", help="Recording file to write (CSV).")] = Path("out/synth.csv"),
    duration_s: Annotated[float | None, typer.Option(
        "--duration", help="Length of the run after the rest segment [s].")] = None,
    engine: Annotated[str, typer.Option(
        "--engine", help="hopplan (its own simulator) or mujoco (an independent engine; the validation "
                         "extra).")] = "hopplan",
    measure: Annotated[str | None, typer.Option(
        "--measure", help="mujoco engine: how it is measured, e.g. rate_hz:62.5,jitter_ms:1,drop:0.02,"
                          "position_mm:1,angle_rad:0.005 (default 100 Hz, no jitter or drops, 0.5 mm, "
                          "0.003 rad).")] = None,
) -> None:
    """Write a synthetic recording: the simulator with concealed effects, mocap noise, a quantised encoder."""
    from hopplan.errors import InputError
    from hopplan.io.output import check_output
    from hopplan.io.recording import write_recording
    from hopplan.model import HopModel
    from hopplan.problem import load_problem

    if engine not in ENGINES:
        raise InputError(f"--engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if measure is not None and engine != "mujoco":
        raise InputError("--measure is for --engine mujoco")
    check_output(out, "--out")
    model = HopModel(load_problem(problem))
    if engine == "mujoco":
        try:
            from hopplan.engines import mujoco as engine_
        except ImportError as exc:
            raise InputError(f"--engine mujoco needs MuJoCo ({exc}): pip install 'hopplan[validation]'") from None

        columns, meta = engine_.synthesize(model, [engine_.parse_effect(s, model) for s in effect or []], seed,
                                           duration_s=duration_s, measurement=engine_.parse_measurement(measure))
    else:
        from hopplan.diagnose.effects import parse
        from hopplan.diagnose.synth import synthesize

        columns, meta = synthesize(model, [parse(spec, model) for spec in effect or []], seed, duration_s=duration_s)
    write_recording(out, columns, meta)
    print(f"wrote {out} ({columns['t'].size} samples, {columns['t'][-1]:.2f} s)")
