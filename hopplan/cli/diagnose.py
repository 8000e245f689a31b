"""Diagnose a recording: locate where it leaves the nominal model and name the left-out physics."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from hopplan.cli.common import AnimateOpt, OutOpt, out_dir, out_folder, user_errors

ANIMATION = "compare.gif"  # in the --out folder, with --animate


@user_errors
def command(
    recording: Annotated[Path, typer.Argument(help="Recording (hopplan-recording v1 CSV).")],
    problem: Annotated[Path | None, typer.Option(
        "--problem", help="Problem file (default: problems/<the recording's problem>.toml, here or in the "
                          "hopplan checkout).")] = None,
    out: OutOpt = None,
    json_path: Annotated[Path | None, typer.Option("--json", help="Write the diagnosis as JSON here.")] = None,
    animate: AnimateOpt = False,
    other_problem: Annotated[bool, typer.Option(
        "--other-problem", help="Diagnose against --problem although the recording's header names another "
                                "(a warning in the report and the JSON).")] = False,
    calibrated: Annotated[Path | None, typer.Option(
        "--calibrated", metavar="FILE.toml", help="Also write a calibrated problem file: the problem plus what the "
                                                  "recording showed (its [physics], masses, gripper latency, the "
                                                  "servo fitted from q4 and q4_cmd), each value with its 95 % "
                                                  "interval; plan and simulate with it.")] = None,
) -> None:
    """Diagnose a recording: locate where it leaves the nominal model and name the left-out physics."""
    from hopplan.figures import worker

    # Forked before the heavy imports (the figures are drawn from plain arrays, figures.diagnosis.Shown):
    # matplotlib loads there while Pinocchio and CasADi load here and the recording is prepared.
    with worker.started((*worker.PRELOAD, "hopplan.figures.diagnosis")):
        _diagnose(recording, problem, out, json_path, animate, other_problem, calibrated)


def _diagnose(recording: Path, problem: Path | None, out: Path | None, json_path: Path | None, animate: bool,
              other_problem: bool, calibrated: Path | None) -> None:
    """`command`'s work, the figure worker started."""
    from hopplan.diagnose import diagnose
    from hopplan.errors import InputError
    from hopplan.figures.diagnosis import FIGURES, figures, report
    from hopplan.io.output import check_output, write_json
    from hopplan.io.recording import check_problem, read_recording
    from hopplan.model import HopModel
    from hopplan.problem import load_problem

    folder = out_folder(out, "diagnose", (*FIGURES, ANIMATION) if animate else FIGURES)
    if json_path is not None:
        check_output(json_path, "--json")
        if json_path.resolve() == folder.resolve():
            raise InputError(f"--json {json_path}: is the --out folder; give a file path")
    if calibrated is not None:
        check_output(calibrated, "--calibrated")
    rec = read_recording(recording)
    if problem is None:
        name = f"{rec.meta['problem']}.toml"
        found = [p for p in (Path("problems") / name, Path(__file__).resolve().parents[2] / "problems" / name)
                 if p.exists()]
        if not found:
            raise InputError(f"{recording}: problem {rec.meta['problem']!r}: no problems/{name}; give --problem")
        problem = found[0]
    prob = load_problem(problem)
    warnings = check_problem(rec, prob, other_problem=other_problem)
    d = diagnose(rec, HopModel(prob))
    cal = None
    if calibrated is not None:
        from hopplan.diagnose.calibrate import calibrate, summary, write_problem

        cal = calibrate(d)
        write_problem(prob, cal, calibrated)
    written = figures(d, d.nominal_columns, d.refit_columns, out_dir(folder))
    if json_path is not None:
        doc = d.to_json()
        if cal is not None:
            doc["calibrated"] = cal.to_json(calibrated)
        write_json(json_path, {**doc, "warnings": [*warnings, *doc["warnings"]]})
        written.append(json_path)
    if animate:
        from hopplan.figures.animate import animate_compare

        model = {"t": d.prepared.t, **{k: v for k, v in d.refit_columns.items() if k != "q4"},
                 "q4": d.prepared.joint.values(d.prepared.t)[0]}
        written.append(animate_compare(d.prepared.model, rec.columns, model, folder / ANIMATION,
                                       title=f"{recording.name}: recording vs refit ({d.chosen.label})",
                                       release_time_s=d.prepared.release_time_s))
    lines = [report(d)]
    if cal is not None:
        lines += summary(cal, calibrated)
        written.append(calibrated)
    print("\n".join([*lines, *(f"warning: {w}" for w in warnings)]))
    print("wrote " + ", ".join(str(p) for p in written))
