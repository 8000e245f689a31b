"""What a long run shows while it works: an estimate line before it starts, then a progress bar
with the time left. Both go to stderr, so that stdout keeps only the results.

Sweeps and reachable sets (`hopplan/cli/_sweeping.py`) time a few rows first; the studies
(`hopplan.diagnose.study`, `hopplan.engines.study`) time their first job (`run_timed`).
"""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any


def duration(seconds: float) -> str:
    """A wall time for a person: '40 s', '3.5 min', '2.0 h'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.1f} min" if seconds < 5400 else f"{seconds / 3600:.1f} h"


def estimate_line(what: str, count: str, seconds: float, processes: int, doing: str, timed: str) -> str:
    """'WHAT: COUNT on N processes, about T of DOING (TIMED)': the line a long run starts with."""
    on = "1 process" if processes == 1 else f"{processes} processes"
    return f"{what}: {count} on {on}, about {duration(seconds)} of {doing} ({timed})"


def announce(line: str | None) -> None:
    """Print an estimate line (if any) on stderr before the run starts."""
    if line is not None:
        print(line, file=sys.stderr, flush=True)


@contextmanager
def progress_bar(total: int, what: str) -> Iterator[Callable[[object], None]]:
    """A rich progress bar on the terminal (stderr) while items complete, with the time left (ETA);
    yields the per-item callback (its argument, the item done, is not read). Off where stderr is
    not a terminal (a log file gets the estimate line only)."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn, TimeRemainingColumn

    console = Console(stderr=True)
    columns = ("{task.description}", BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TimeRemainingColumn())
    with Progress(*columns, console=console, disable=not console.is_terminal) as bar:
        task = bar.add_task(what, total=total)
        yield lambda _item: bar.advance(task)


def run_timed(fn: Callable[..., Any], jobs: Sequence[tuple], workers: int, what: str, noun: str,
              doing: str) -> list[Any]:
    """fn(*job) for every job, in order: the first here, timed, for the estimate line; the rest on
    `workers` processes under a progress bar. `noun` counts the jobs ('recordings'), `doing` says
    what the time is spent on ('diagnosing')."""
    from concurrent.futures import ProcessPoolExecutor

    start = time.perf_counter()
    out = [fn(*jobs[0])]
    per_job = time.perf_counter() - start
    rest = jobs[1:]
    procs = max(1, min(workers, len(rest)))
    announce(estimate_line(what, f"{len(jobs)} {noun}", per_job * len(rest) / procs, procs, f"{doing} the rest",
                           f"the first took {duration(per_job)} here; others may take longer"))
    with progress_bar(len(jobs), what) as advance:
        advance(out[0])
        if rest:
            with ProcessPoolExecutor(procs) as pool:
                for item in pool.map(fn, *zip(*rest, strict=True)):
                    out.append(item)
                    advance(item)
    return out


def leave_interrupts_to_parent() -> None:
    """A process pool's initializer: ignore Ctrl-C in the worker (the terminal sends it to the whole
    process group); the parent stops the pool and reports the interrupt once (a worker would print a
    traceback each)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
