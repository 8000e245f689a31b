"""What `hopplan sweep` and `hopplan reach` share: angle lists, run options, the estimate (the line and
the progress bar are hopplan.progress's).

Not a subcommand itself (it defines no `command`). The estimate and the bar go to stderr, so that
stdout keeps only the results.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Annotated

import typer

from hopplan.errors import InputError, RunFailedError
from hopplan.progress import duration, estimate_line

if TYPE_CHECKING:  # the sweep library is imported inside each command, not at --help
    from hopplan.sweep import PairFlyer, SweepPoint, SweepRow

ESTIMATE_ROWS = 500  # runs of this many rows or more are timed and estimated first (2 s of rows and up on 2 cores)
TIMED_ROWS = 5  # rows flown to time one, spread over the grid, after one warm-up row

ModeOpt = Annotated[str, typer.Option(
    "--mode", help="servo: fly the problem's servo on the nominal command; max: the fastest toss the "
    "servo limits allow at each release angle.")]
WorkersOpt = Annotated[int | None, typer.Option(
    "--workers", help="Local processes to run rows on (default: every core).")]
SchedulerOpt = Annotated[str | None, typer.Option(
    "--scheduler", help="Run on the Dask distributed cluster at this address (tcp://HOST:PORT); "
    "its workers need hopplan installed.")]


def _numbers(text: str, option: str) -> list[float]:
    """'60,45,30' -> [60.0, 45.0, 30.0]; one InputError line naming the option for anything else."""
    out = []
    for item in text.split(","):
        try:
            value = float(item)
        except ValueError:
            raise InputError(f"{option}: {item.strip()!r} is not an angle in degrees (in {text!r})") from None
        if not math.isfinite(value):
            raise InputError(f"{option}: {item.strip()!r} is not a finite angle in degrees")
        out.append(value)
    return out


def degrees_list(text: str, option: str) -> list[float]:
    """'60,45,30' [deg] -> radians."""
    return [math.radians(v) for v in _numbers(text, option)]


def degrees_range(text: str, option: str) -> list[float]:
    """'FROM:TO:STEP' [deg] -> radians from FROM toward TO, TO included where the step lands on it."""
    if text.count(":") != 2:
        raise InputError(f"{option}: {text!r} is not FROM:TO:STEP in degrees, e.g. 60:30:-15")
    start, stop, step = _numbers(text.replace(":", ","), option)
    if step == 0.0 or (stop - start) * step < 0.0:
        raise InputError(f"{option}: the step of {text!r} must be non-zero and go from FROM toward TO")
    n = math.floor((stop - start) / step + 1e-9) + 1
    from hopplan.sweep import MAX_ROWS

    if n > MAX_ROWS:
        raise InputError(f"{option}: {text!r} gives {n:.3g} angles, more than the {MAX_ROWS} rows a sweep flies; "
                         f"give a larger step")
    # Counted in degrees and rounded, so that 85:0:-5 ends at 0 deg exactly.
    return [math.radians(round(start + k * step, 9)) for k in range(n)]


def one_of(first: tuple[str, str | None], second: tuple[str, str | None],
           parse: tuple[Callable[[str, str], list[float]], Callable[[str, str], list[float]]],
           default_deg: float) -> list[float]:
    """Angles [rad] from whichever of two options was given, or [default_deg] if neither was."""
    (name1, text1), (name2, text2) = first, second
    if text1 is not None and text2 is not None:
        raise InputError(f"give {name1} or {name2}, not both")
    if text1 is not None:
        return parse[0](text1, name1)
    if text2 is not None:
        return parse[1](text2, name2)
    return [math.radians(default_deg)]


def estimate(flyer: PairFlyer, points: Sequence[SweepPoint], what: str, workers: int | None,
             scheduler: str | None) -> str | None:
    """For a run of ESTIMATE_ROWS rows or more: one line with its rows and the expected wall time of
    flying them (the rows alone: not the start of the processes nor the figures), from flying
    TIMED_ROWS rows of it here first (a fraction of a second); None for a shorter run."""
    n = len(points)
    if n < ESTIMATE_ROWS:
        return None
    from hopplan.sweep import local_workers

    procs = None if scheduler is not None else min(local_workers(workers), n)
    flyer(points[0])  # the first row in a process builds its caches: not timed
    sample = points[:: max(1, n // TIMED_ROWS)][:TIMED_ROWS]
    start = time.perf_counter()
    for point in sample:
        flyer(point)
    per_row = (time.perf_counter() - start) / len(sample)
    timed = f"{per_row * 1e3:.0f} ms a row, timed on {len(sample)} rows here"
    if procs is None:
        return (f"{what}: {n} rows on the Dask cluster at {scheduler}: {duration(n * per_row)} of work "
                f"to share among its workers ({timed})")
    return estimate_line(what, f"{n} rows", n * per_row / procs, procs, "flying them", timed)


def report_failures(rows: Sequence[SweepRow], out: Callable[[str], None]) -> None:
    """One line on how many rows failed and the first reason (the rest are in the table); if every row
    failed, that line is the error of a failed run (RunFailedError: exit 1, the table still written)."""
    failed = [r for r in rows if not r.ok]
    if not failed:
        return
    line = f"{len(failed)} of {len(rows)} rows could not be flown (see status); first: {failed[0].status}"
    if len(failed) == len(rows):
        raise RunFailedError(line)
    out(line)
