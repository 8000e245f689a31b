"""The diagnosis's fits on forked worker processes: each batch (the singles, the forward search's
pairs) is independent once the recording is prepared, so on two cores it takes about half the wait.

`Fitter` forks its workers once the recording is prepared and the nominal fit has warmed the
predictor's caches; a worker reads the prepared recording and the effects from what it inherited
(only labels, starts and the scans' results travel), so each fit is the one `fit.fit` makes here;
a slow effect's scan grid is split over them too (`scanned`), and so are the ends of the profile-likelihood
intervals (`profile_ends`) and a fit made alone's finite differences (`residuals`). A slow effect's fits
would often be batches of one, one after another (its single, then beside each fit on the search's
way): those that the search will ask for are fitted ahead, beside its single (`fits`' `ahead`).
Where fork is not available, this process already runs threads, or one worker is asked for, the
fits run here, in order: the same fits.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from types import TracebackType

import numpy as np

from hopplan.diagnose.effects import Effect
from hopplan.diagnose.fit import Bar, Fit, Hypothesis, fit, profile_end, residuals, scan_costs, scan_start
from hopplan.diagnose.prepare import Prepared
from hopplan.progress import leave_interrupts_to_parent

Job = tuple[Hypothesis, np.ndarray | None]  # a hypothesis and its start (None: the effects' own starts)
_inherited: dict[str, object] = {}  # set just before the workers fork: "prep", "effects" (label -> Effect)


def available_cores() -> int:
    """The CPUs this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


class Fitter:
    """`fits(jobs)`: `fit.fit` of each job, on `workers` forked processes where that is possible."""

    def __init__(self, prep: Prepared, effects: Sequence[Effect], workers: int, nominal: Fit,
                 bar: Callable[[Fit], Bar]) -> None:
        self.prep, self.effects, self.workers = prep, {e.label: e for e in effects}, workers
        self.pool: ProcessPoolExecutor | None = None
        self.bar = bar
        self.bars = [bar(nominal)]  # the fits made so far, as a slow fit's `bars`
        self.kept: dict[tuple, Fit] = {}  # the fits made ahead (`fits`), not yet asked for

    def __enter__(self) -> Fitter:
        if self.workers > 1 and "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1:
            _inherited.update(prep=self.prep, effects=self.effects)
            self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("fork"),
                                            initializer=leave_interrupts_to_parent)
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if self.pool is not None:
            self.pool.shutdown(cancel_futures=True)
            self.pool = None
        _inherited.clear()

    def scanned(self, effect: Effect) -> None:
        """Where `effect` has a scan grid and no start from it yet, its grid's misfits split over
        the workers (the scan is a slow effect's first cost), its start kept on the prepared
        recording for the fits."""
        if self.pool is None or not effect.scan or effect.label in self.prep.scans:
            return
        parts = np.array_split(np.arange(len(effect.scan)), self.workers)
        costs = [c for chunk in self._submitted([(_scan_costs, (effect.label, part.tolist())) for part in parts])
                 for c in chunk]
        self.prep.scans[effect.label] = scan_start(self.prep, effect, costs)

    def fits(self, jobs: Sequence[Job], ahead: Sequence[Job] = ()) -> list[Fit]:
        """The jobs' fits, in order (a scan one of them made is kept on the prepared recording); a slow
        fit's bars are the BICs of the fits made before the batch. With workers, the `ahead` jobs
        (those likely asked for next) are fitted in the same batch and kept: a later call asking for
        the same job (hypothesis and start) gets that fit, made with the bars of its own batch (a
        slow fit that would otherwise be a batch of one, after another, runs beside it)."""
        out: list[Fit | None] = [self.kept.pop(_key(job), None) for job in jobs]
        todo = [job for job, f in zip(jobs, out, strict=True) if f is None]
        asked = {_key(job) for job in todo} | set(self.kept)
        extra = [job for job in ahead if self.pool is not None and _key(job) not in asked]
        made = iter(self._fitted([*todo, *extra]))
        out = [f if f is not None else next(made) for f in out]
        self.kept.update((_key(job), next(made)) for job in extra)
        self.bars += [self.bar(f) for f in out]
        return out

    def _fitted(self, jobs: Sequence[Job]) -> list[Fit]:
        """`fit.fit` of each job, from the bars of the fits made so far."""
        bars = tuple(self.bars)
        if self.pool is None or len(jobs) < 2:  # a fit alone: its finite differences on the workers
            columns = self.residuals if self.pool is not None else None
            return [fit(self.prep, hyp, start, bars, columns) for hyp, start in jobs]
        out = []
        for f, scans in self._submitted([(_fit, (tuple(e.label for e in hyp.effects), start,
                                                 dict(self.prep.scans), bars)) for hyp, start in jobs]):
            self.prep.scans.update(scans)
            out.append(f)
        return out

    def residuals(self, hyp: Hypothesis, points: list[np.ndarray]) -> list[np.ndarray]:
        """`fit.residuals` of the hypothesis at each point (its variables, unscaled), on the workers
        (`fit.Columns`)."""
        assert self.pool is not None
        labels = tuple(e.label for e in hyp.effects)
        return self._submitted([(_residuals, (labels, x)) for x in points])

    def profile_ends(self, hyp: Hypothesis, f: Fit, jobs: list[tuple[int, float]]) -> list[float]:
        """`fit.profile_end` of each (variable, side) of fit f, on the workers (`fit.Ends`)."""
        if self.pool is None or len(jobs) < 2:
            return [profile_end(self.prep, hyp, f, i, sign) for i, sign in jobs]
        labels = tuple(e.label for e in hyp.effects)
        return self._submitted([(_profile_end, (labels, f, i, sign)) for i, sign in jobs])

    def _submitted(self, calls: Sequence[tuple[Callable, tuple]]) -> list:
        """Each call's result, computed on the workers."""
        assert self.pool is not None
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # the workers fork at the first
        try:  # submit: they inherit Ctrl-C held off until they ignore it
            futures = [self.pool.submit(fn, *args) for fn, args in calls]
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
        return [future.result() for future in futures]


def _key(job: Job) -> tuple:
    """What makes a job's fit: its effects and its start."""
    hyp, start = job
    return tuple(e.label for e in hyp.effects), None if start is None else np.asarray(start, dtype=float).tobytes()


def _hypothesis(labels: tuple[str, ...]) -> Hypothesis:
    """In a worker: the hypothesis of these effects (by label, from what it inherited)."""
    effects = _inherited["effects"]
    return Hypothesis(tuple(effects[label] for label in labels))


def _scan_costs(label: str, points: list[int]) -> list[float]:
    """In a worker: the misfits at these points of an effect's scan grid."""
    return scan_costs(_inherited["prep"], _inherited["effects"][label], points)


def _residuals(labels: tuple[str, ...], x: np.ndarray) -> np.ndarray:
    """In a worker: a hypothesis's residuals at variables x."""
    return residuals(_inherited["prep"], _hypothesis(labels), x)


def _profile_end(labels: tuple[str, ...], f: Fit, i: int, sign: float) -> float:
    """In a worker: one end of a fit's profile-likelihood interval."""
    return profile_end(_inherited["prep"], _hypothesis(labels), f, i, sign)


def _fit(labels: tuple[str, ...], start: np.ndarray | None, scans: dict, bars: tuple[Bar, ...]) -> tuple[Fit, dict]:
    """In a worker: one fit, and the scans it knows of (the parent's and any it made)."""
    prep = _inherited["prep"]
    prep.scans.update(scans)
    return fit(prep, _hypothesis(labels), start, bars), dict(prep.scans)
