"""A forked figure worker: matplotlib's import and the drawing overlap the command's own work.

Importing matplotlib and drawing a hop's three figures cost about as much CPU as all
the rest of `hopplan simulate`. With two cores or more that need not add to the wait:
`started()`, entered by a command that will draw (before its own heavy imports), forks
a worker that imports matplotlib and the figure modules at once and then waits (the calls
it is sent carry arrays and link shapes, not the model: it never imports Pinocchio). `drawing`
(or `draw`) sends it the figure calls (module-level functions and their arguments, pickled); the
worker renders each PNG into memory (figures.hop.rendering), the calls split over two
processes (the worker and one forked from it once matplotlib is loaded), and sends the bytes back;
this process writes them through io.output.atomic_path, so output claims, the
all-or-nothing commit and interrupts work as for any other file. Where fork is not
available, the process already runs threads, or the worker fails, the figures are drawn here:
the same figures, the same files.
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager, suppress
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

Call = tuple[Callable[..., None], tuple, dict]  # a figure function, its positional and keyword arguments
PRELOAD = ("matplotlib.backends.backend_agg", "matplotlib.figure", "hopplan.figures.hop")
SHARED = ("numpy",)  # what both sides import: imported before the fork, so once (it shares the pages)


@dataclass
class _Worker:
    pid: int
    send: IO[bytes]
    receive: IO[bytes]

    def submit(self, calls: Sequence[Call]) -> bool:
        """Send the calls to the worker; False if it cannot take them."""
        try:
            pickle.dump(list(calls), self.send, protocol=pickle.HIGHEST_PROTOCOL)
            self.send.flush()
        except (OSError, pickle.PickleError, AttributeError, TypeError):
            return False
        return True

    def collect(self) -> dict[Path, bytes] | None:
        """The PNG bytes of each file the submitted calls write, or None if the worker failed."""
        try:
            status, rendered = pickle.load(self.receive)
        except (OSError, EOFError, pickle.PickleError, AttributeError, TypeError):
            return None
        return rendered if status == "ok" else None

    def stop(self) -> None:
        """Close the pipes and reap the worker (killed first if it is still waiting)."""
        for f in (self.send, self.receive):
            with suppress(OSError):
                f.close()
        with suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGKILL)
        os.waitpid(self.pid, 0)


_worker: _Worker | None = None  # started by `started`, used once by `draw`


@contextmanager
def started(preload: Sequence[str] = PRELOAD) -> Iterator[None]:
    """Within this block, `drawing` hands its figures to a worker forked now (if this process can fork)."""
    global _worker
    if _worker is not None or not hasattr(os, "fork") or threading.active_count() > 1 or (os.cpu_count() or 1) < 2:
        yield
        return
    import importlib

    for name in SHARED:
        importlib.import_module(name)
    down_r, down_w = os.pipe()
    up_r, up_w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the worker: never returns into the command
        code = 1
        try:
            os.close(down_w)
            os.close(up_r)
            code = _serve(os.fdopen(down_r, "rb"), os.fdopen(up_w, "wb"), preload)
        finally:
            os._exit(code)
    os.close(down_r)
    os.close(up_w)
    _worker = _Worker(pid, os.fdopen(down_w, "wb"), os.fdopen(up_r, "rb"))
    try:
        yield
    finally:
        worker, _worker = _worker, None
        if worker is not None:
            worker.stop()


def _serve(receive: IO[bytes], send: IO[bytes], preload: Sequence[str]) -> int:
    """The worker's life: import, wait for the calls, render them, send the bytes (or the failure) back."""
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # an interrupt is the command's to handle; it then stops us
    try:
        for name in preload:
            importlib.import_module(name)
    except Exception:
        pass  # the calls will fail too, and the command draws them itself
    try:
        calls = pickle.load(receive)
    except (EOFError, OSError):
        return 0
    pickle.dump(_render_split(calls), send, protocol=pickle.HIGHEST_PROTOCOL)
    send.flush()
    return 0


def _render(calls: Sequence[Call]) -> tuple[str, Any]:
    """("ok", the PNG bytes by path) of the calls made here, or ("failed", why)."""
    from hopplan.figures.hop import rendering

    try:
        with rendering() as rendered:
            for fn, args, kwargs in calls:
                fn(*args, **kwargs)
    except Exception as exc:  # reported; the command then draws the figures itself
        return "failed", repr(exc)
    return "ok", rendered


def _render_split(calls: Sequence[Call]) -> tuple[str, Any]:
    """`_render`, with the calls split in two contiguous halves on two cores: the later half in a process
    forked from this one (matplotlib is loaded already), the earlier half here."""
    half = (len(calls) + 1) // 2
    if len(calls) < 2:
        return _render(calls)
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.close(r)
            with os.fdopen(w, "wb") as out:
                pickle.dump(_render(calls[half:]), out, protocol=pickle.HIGHEST_PROTOCOL)
            code = 0
        finally:
            os._exit(code)
    os.close(w)
    mine = _render(calls[:half])
    try:
        with os.fdopen(r, "rb") as inp:
            theirs = pickle.load(inp)
    except (EOFError, OSError, pickle.PickleError):
        theirs = ("failed", "the second figure process died")
    os.waitpid(pid, 0)
    if mine[0] != "ok":
        return mine
    if theirs[0] != "ok":
        return theirs
    return "ok", {**mine[1], **theirs[1]}


@contextmanager
def drawing(calls: Sequence[Call]) -> Iterator[None]:
    """Make the figures of `calls` (each call writes its files through figures.hop.save) while the block runs.

    In the worker if one was started (it gets the calls on entry, its files are written on exit), else in
    this process on exit; if the block raises, no figure is written.
    """
    global _worker
    worker, _worker = _worker, None  # a worker serves one batch
    try:
        submitted = worker is not None and worker.submit(calls)
        yield
        rendered = worker.collect() if submitted else None
    finally:
        if worker is not None:
            worker.stop()
    if rendered is not None:
        from hopplan.io.output import atomic_path

        for path, data in rendered.items():
            with atomic_path(path) as tmp:
                tmp.write_bytes(data)
        return
    for fn, args, kwargs in calls:
        fn(*args, **kwargs)


def draw_split(calls: Sequence[Call]) -> None:
    """Make the figures of `calls` now, on two cores: by the worker where one was started (`draw`: it
    has matplotlib loaded and splits them itself), else in this process and one forked from it once
    matplotlib is loaded (the calls in two halves, as the worker splits them: for a command that has
    nothing else to do meanwhile, `diagnose`); one after the other where this process cannot fork (or
    runs threads) or the split fails: the same figures, the same files."""
    if _worker is not None:
        draw(calls)
        return
    rendered = None
    if hasattr(os, "fork") and threading.active_count() == 1 and (os.cpu_count() or 1) > 1 and len(calls) > 1:
        import importlib

        for name in PRELOAD:
            importlib.import_module(name)
        status, rendered = _render_split(calls)
        rendered = rendered if status == "ok" else None
    if rendered is None:
        for fn, args, kwargs in calls:
            fn(*args, **kwargs)
        return
    from hopplan.io.output import atomic_path

    for path, data in rendered.items():
        with atomic_path(path) as tmp:
            tmp.write_bytes(data)


def draw(calls: Sequence[Call]) -> None:
    """Make the figures of `calls` now (`drawing` with nothing to do meanwhile)."""
    with drawing(calls):
        pass
