"""Sweeps: the launch of each vehicle over a grid of (start angle, release angle) pairs.

One row per pair. `servo` mode flies the problem file's servo on the nominal command
(start to release at the problem's release rate); `max` mode flies the fastest toss the
servo limits allow at that release angle with the plans' settle cruise before the release
(hopplan.plan.fastest_toss: what a plan can fly). A pair that cannot
be flown (outside the joint limits, a command or solve that fails) becomes a row whose
`status` gives the reason; the rest of the sweep still completes.

Rows run on every local core by default (a process pool), or on a Dask distributed
cluster (`scheduler="tcp://host:port"`); either way the rows are the same and come back
in the order of the points.
"""

from __future__ import annotations

import math
import os
import signal
import threading
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hopplan.commands import default_command, make_command
from hopplan.errors import HopplanError, InputError
from hopplan.io.output import atomic_path
from hopplan.model import HopModel, model_of
from hopplan.problem import Problem
from hopplan.progress import leave_interrupts_to_parent
from hopplan.results import Release
from hopplan.servo import make_servo
from hopplan.simulate import launch

MAX_ROWS = 100_000  # rows one sweep may fly (about 20 min at 2.1 s per 200 rows on 2 cores)
CONNECT_TIMEOUT_S = 10.0  # how long to try to reach a Dask scheduler
ROW_RTOL = 1e-7  # integrator tolerance per row: launch velocities to about 1e-6 relative, twice as fast

Mode = Literal["servo", "max"]
MODES: tuple[str, ...] = ("servo", "max")

# Row columns. `ab1_release_heading_deg` is AB1's body heading when it leaves (the stack turns
# during the toss, from `stack_heading_deg`); `release_rate_deg_s` is the joint rate the simulated q4 has at release,
# `command_rate_deg_s` the rate its command asked for there (both signed: + where the toss
# increases q4); `binding_limit` is the servo limit that sets a `max` mode toss (empty in
# `servo` mode); `status` is `ok` or the reason the pair could not be flown.
COLUMNS = (
    "start_angle_deg", "release_angle_deg", "stack_heading_deg", "release_rate_deg_s", "toss_time_s",
    "ab1_vx", "ab1_vy", "ab1_speed", "ab1_direction_deg", "ab1_spin_deg_s",
    "ab2_vx", "ab2_vy", "ab2_speed", "ab2_direction_deg", "ab2_spin_deg_s",
    "relative_speed", "ab1_release_heading_deg", "command_rate_deg_s", "binding_limit", "status",
)
UNITS = "angles in deg, rates in deg/s, velocities and speeds in m/s in the table frame, times in s."


@dataclass(frozen=True)
class SweepPoint:
    """One pair of the grid: q4 at rest before the toss and at release [rad]."""

    start_rad: float
    release_rad: float


@dataclass(frozen=True)
class SweepRow:
    """What one pair gives: the release (None if the pair failed) and its status."""

    point: SweepPoint
    stack_heading_rad: float  # AB1 body heading before the toss, in the table frame
    release: Release | None
    command_rate_rad_s: float | None = None  # signed: toward the release angle
    binding_limit: str = ""
    status: str = "ok"

    @property
    def ok(self) -> bool:
        """True where the pair was flown."""
        return self.release is not None

    def columns(self) -> dict[str, float | str | None]:
        """The row in COLUMNS order and units; None where a failed row has no value."""
        row: dict[str, float | str | None] = dict.fromkeys(COLUMNS)
        row["start_angle_deg"] = math.degrees(self.point.start_rad)
        row["release_angle_deg"] = math.degrees(self.point.release_rad)
        row["stack_heading_deg"] = math.degrees(self.stack_heading_rad)
        row["binding_limit"] = self.binding_limit
        row["status"] = self.status
        r = self.release
        if r is None:
            return row
        row["release_rate_deg_s"] = math.degrees(r.rate_rad_s)
        row["toss_time_s"] = r.time_s
        for name, vehicle in (("ab1", r.ab1), ("ab2", r.ab2)):
            row[f"{name}_vx"], row[f"{name}_vy"] = (float(v) for v in vehicle.velocity_m_s)
            row[f"{name}_speed"] = vehicle.speed_m_s
            row[f"{name}_direction_deg"] = math.degrees(vehicle.direction_rad)
            row[f"{name}_spin_deg_s"] = math.degrees(vehicle.spin_rad_s)
        row["relative_speed"] = math.dist(r.ab1.velocity_m_s, r.ab2.velocity_m_s)
        row["ab1_release_heading_deg"] = math.degrees(r.ab1_pose[2])
        if self.command_rate_rad_s is not None:
            row["command_rate_deg_s"] = math.degrees(self.command_rate_rad_s)
        return row

    def to_json(self) -> dict[str, float | str | None]:
        """The row as JSON: `columns()`."""
        return self.columns()


@dataclass(frozen=True)
class PairFlyer:
    """Flies one (start, release) pair in a mode and gives its row: picklable, so any process
    or Dask worker can run it (the model travels as its problem; see `__reduce__`)."""

    model: HopModel
    mode: Mode = "servo"
    servo: str | None = None  # servo model for `servo` mode (default: the problem file's)
    release_rate_rad_s: float | None = None  # `servo` mode command rate (default: the problem's)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"--mode: unknown mode {self.mode!r}; choose one of {', '.join(MODES)}")
        if self.mode == "max" and (self.servo is not None or self.release_rate_rad_s is not None):
            raise InputError("--servo and --release-rate apply to --mode servo only")
        make_servo(self.problem, self.servo)  # an unknown servo name fails here, not in every row
        limit = self.problem.command.max_velocity_rad_s
        if self.release_rate_rad_s is not None and not 0.0 < self.release_rate_rad_s <= limit:
            raise InputError(
                f"--release-rate {math.degrees(self.release_rate_rad_s):g} deg/s must be above 0 and at most "
                f"the command limit {math.degrees(limit):.4g} deg/s ([command] max_velocity_rad_s of "
                f"{self.problem.label})")

    @property
    def problem(self) -> Problem:
        """The problem file's content the rows are flown for."""
        return self.model.problem

    def __reduce__(self) -> tuple:
        """Pickle the model as its problem: each process makes its model once (`model_of`) and keeps
        the caches on it, instead of unpickling chains and CasADi functions with every row."""
        return _flyer, (self.model.problem, self.mode, self.servo, self.release_rate_rad_s)

    def __dask_tokenize__(self) -> tuple:
        """Dask's identity of the flyer: what it pickles as (not the model's caches, whose
        CasADi and Pinocchio objects do not tokenize deterministically)."""
        return type(self).__qualname__, self.model.problem.model_dump_json(), self.mode, self.servo, \
            self.release_rate_rad_s

    def describe(self) -> str:
        """One sentence on how the rows were flown, for the tables' readers."""
        if self.mode == "max":
            return ("Mode max: the fastest toss the [command] and [servo] limits allow for each pair "
                    "(hopplan.plan.fastest_toss) with the release after the servo's settle cruise, as in "
                    "every plan (the fastest toss `hopplan plan` can fly), the joint following its command "
                    "exactly (ideal servo).")
        rate = self.release_rate_rad_s
        rate_deg = math.degrees(rate) if rate is not None else self.problem.defaults.simulate.release_rate_deg_s
        return (f"Mode servo: the {make_servo(self.problem, self.servo).name} servo model flies the nominal "
                f"command, from rest at the start angle to {rate_deg:g} deg/s at the release angle "
                "within the [command] limits.")

    def __call__(self, point: SweepPoint) -> SweepRow:
        """The row of one pair; a pair that cannot be flown gives a row with the reason."""
        heading = math.radians(self.problem.initial_pose.theta_deg)
        try:
            release, rate, limit = self._fly(point)
        except HopplanError as exc:  # outside the limits, no command, no feasible toss, ...
            return SweepRow(point, heading, None, status=str(exc))
        except np.linalg.LinAlgError as exc:  # a singular solve inside the simulation
            return SweepRow(point, heading, None, status=f"the simulation failed: {exc}")
        return SweepRow(point, heading, release, rate, limit)

    def _fly(self, point: SweepPoint) -> tuple[Release, float, str]:
        """(release, commanded release rate [rad/s], binding limit) of one pair."""
        if self.mode == "servo":
            command = default_command(self.problem, point.start_rad, point.release_rad, self.release_rate_rad_s)
            release = launch(self.model, command, servo=make_servo(self.problem, self.servo), rtol=ROW_RTOL)
            return release, command.release_rate_rad_s, ""
        from hopplan.plan import fastest_toss  # CasADi: loaded only where max mode runs

        # The fastest toss is one the servo can follow within its limits: the joint follows
        # its command exactly (the ideal servo), as the planner's torque check assumes.
        toss = fastest_toss(self.model, point.start_rad, point.release_rad)
        command = make_command(self.problem, point.start_rad, point.release_rad, toss.release_rate_rad_s)
        release = launch(self.model, command, servo=make_servo(self.problem, "ideal"), rtol=ROW_RTOL)
        return release, toss.release_rate_rad_s, toss.binding


def _flyer(problem: Problem, mode: Mode, servo: str | None, release_rate_rad_s: float | None) -> PairFlyer:
    """A flyer unpickled: its model is this process's one for `problem`."""
    return PairFlyer(model_of(problem), mode, servo, release_rate_rad_s)


def grid(start_rads: Sequence[float], release_rads: Sequence[float]) -> list[SweepPoint]:
    """Every (start, release) pair, start angles outermost, in the order given; at most MAX_ROWS."""
    if len(start_rads) * len(release_rads) > MAX_ROWS:
        raise InputError(f"{len(start_rads)} start and {len(release_rads)} release angles: "
                         f"{len(start_rads) * len(release_rads):.3g} rows, more than the {MAX_ROWS} a sweep flies")
    return [SweepPoint(s, r) for s in start_rads for r in release_rads]


def local_workers(workers: int | None) -> int:
    """The local processes a sweep runs on: `workers`, or every core where it is None (at least 1)."""
    workers = (os.cpu_count() or 1) if workers is None else workers
    if workers < 1:
        raise InputError(f"--workers must be at least 1 (got {workers})")
    return workers


def run_sweep(
    flyer: PairFlyer,
    points: Sequence[SweepPoint],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_row: Callable[[SweepRow], None] | None = None,
) -> list[SweepRow]:
    """Rows for `points`, in their order, on `workers` local processes (default: every core)
    or on the Dask cluster at `scheduler`; `on_row` is called as each row completes."""
    on_row = on_row or (lambda row: None)
    if scheduler is not None:
        if workers is not None:
            raise InputError("give --workers or --scheduler, not both (the cluster has its own workers)")
        return _on_dask(flyer, points, scheduler, on_row)
    workers = local_workers(workers)
    if workers == 1 or len(points) <= 1:
        rows = []
        for point in points:
            rows.append(flyer(point))
            on_row(rows[-1])
        return rows
    with _interrupt_flag() as interrupted:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(points)), initializer=leave_interrupts_to_parent)
        try:
            held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})  # the workers start in submit:
            try:  # they inherit Ctrl-C held off until they ignore it
                futures = [pool.submit(flyer, point) for point in points]
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
            _collect(futures, on_row, interrupted)
            return [future.result() for future in futures]
        finally:  # on an interrupt, drop the rows not started yet instead of waiting for them
            pool.shutdown(cancel_futures=True)


@contextmanager
def _interrupt_flag() -> Iterator[threading.Event]:
    """Ctrl-C sets the yielded flag, for as long as the pool lives, and is raised on leaving.

    A KeyboardInterrupt raised inside the executor (its submit, its waits, its shutdown) can
    leave one of its locks held or its state half made: a sweep hung after Ctrl-C, or went on
    to the end as if none came. So the signal only sets a flag, from before the pool starts
    until it has shut down, and the interrupt is raised where the pool's code is not running.
    """
    interrupted = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: interrupted.set())
    try:
        yield interrupted
    finally:
        signal.signal(signal.SIGINT, previous)
    if interrupted.is_set():
        raise KeyboardInterrupt


def _collect(futures: list, on_row: Callable[[SweepRow], None], interrupted: threading.Event) -> None:
    """Hand each row to `on_row` as it completes, until all are done or `interrupted` is set."""
    pending = set(futures)
    while pending and not interrupted.is_set():
        done, pending = wait(pending, timeout=0.1, return_when=FIRST_COMPLETED)
        for future in done:
            on_row(future.result())
    if interrupted.is_set():
        raise KeyboardInterrupt


def _on_dask(flyer: PairFlyer, points: Sequence[SweepPoint], address: str,
             on_row: Callable[[SweepRow], None]) -> list[SweepRow]:
    """The sweep on a Dask distributed cluster (its workers need hopplan installed)."""
    from distributed import Client
    from distributed import as_completed as dask_completed
    from distributed.comm.addressing import parse_address, parse_host_port

    try:  # before a Client exists: a half-made one spends 20 s closing and then prints a traceback
        scheme, where = parse_address(address)
        if scheme in ("tcp", "tls", "ws", "wss"):
            parse_host_port(where)
    except ValueError as exc:
        raise InputError(f"--scheduler {address}: not a Dask scheduler address (tcp://HOST:PORT): {exc}") from None
    try:
        client = Client(address, timeout=f"{CONNECT_TIMEOUT_S}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"--scheduler {address}: cannot connect to a Dask scheduler: {exc}") from None
    with client:
        tag = uuid.uuid4().hex[:8]
        futures = client.map(flyer, points, key=[f"hopplan-sweep-{tag}-{i}" for i in range(len(points))])
        for future in dask_completed(futures, loop=client.loop):
            on_row(future.result())
        return client.gather(futures)


def _cell(value: float | str | None, markdown: bool) -> str:
    if value is None:
        return "-" if markdown else ""
    if isinstance(value, str):
        return value.replace("|", "\\|") if markdown else value
    return f"{value:.5g}" if markdown else f"{value:.10g}"


def write_csv(rows: Sequence[SweepRow], path: Path) -> None:
    """Write the rows as CSV (header COLUMNS; empty cells where a failed row has no value)."""
    import csv

    with atomic_path(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(COLUMNS)
        for row in rows:
            out.writerow([_cell(v, False) for v in row.columns().values()])


def write_markdown(rows: Sequence[SweepRow], path: Path, *, title: str, notes: Sequence[str] = ()) -> None:
    """Write the rows as a Markdown table a person can paste into a report, after its notes."""
    lines = [f"# {title}", "", *notes, *([""] if notes else []), f"Units: {UNITS}", "",
             "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(v, True) for v in row.columns().values()) + " |" for row in rows]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
