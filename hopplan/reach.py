"""The reachable set: which launch directions and speeds a pair of vehicles can reach at all.

A sweep over every (start, release) pair of a grid across the q4 joint limits. Because the
stack is at rest before the toss and only q4 moves, the configuration at release is set by
the start and release angles alone, and each vehicle's launch velocity is that
configuration's map times the joint rate (docs/physics.md): a pair fixes the launch direction and
its fastest toss the top speed; any slower launch in that direction is reachable too, with
a slower toss. The envelope keeps, per sector of AB1's launch direction, the pair that
launches fastest; the angles it needs are in its row. AB2 leaves the opposite way (the
linear momentum stays zero), its speed in the ratio of the vehicle masses.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopplan.errors import InputError
from hopplan.model import HopModel
from hopplan.sweep import PairFlyer, SweepPoint, SweepRow, run_sweep, write_csv, write_markdown

MAX_PAIRS = 100_000  # start and release pairs one reach may fly (a 0.67 deg step over 210 deg)
REACH_FILES = ("reach.csv", "reach.md", "reach_grid.csv", "reach.png")  # what write_reach writes


@dataclass(frozen=True)
class Reach:
    """Every flown pair of the grid and the envelope (the fastest pair per direction sector)."""

    rows: tuple[SweepRow, ...]
    envelope: tuple[SweepRow, ...]

    def to_json(self) -> dict:
        """Every row and the envelope's rows, as JSON."""
        return {"rows": [r.to_json() for r in self.rows], "envelope": [r.to_json() for r in self.envelope]}


def joint_grid(model: HopModel, step_rad: float) -> list[float]:
    """q4 angles [rad] from the lower to the upper joint limit, both included, at most `step_rad` apart."""
    if not step_rad > 0.0:
        raise InputError(f"--step must be above 0 deg (got {math.degrees(step_rad):g})")
    q4 = model.problem.joints.q4
    lo, hi = q4.lower, q4.upper
    n = math.ceil((hi - lo) / step_rad - 1e-9) + 1
    if n * (n - 1) > MAX_PAIRS:
        least = math.degrees(hi - lo) / (math.isqrt(MAX_PAIRS) - 1)
        raise InputError(f"--step {math.degrees(step_rad):g} deg: {n * (n - 1):.3g} start and release pairs to fly, "
                         f"more than {MAX_PAIRS}; give a step of at least {least:.2f} deg")
    return [float(a) for a in np.linspace(lo, hi, n)]


def reach_points(model: HopModel, step_rad: float) -> list[SweepPoint]:
    """Every ordered pair of distinct grid angles: start angles outermost."""
    angles = joint_grid(model, step_rad)
    return [SweepPoint(s, r) for s in angles for r in angles if s != r]


def envelope(rows: Sequence[SweepRow], sector_rad: float) -> tuple[SweepRow, ...]:
    """Per `sector_rad` wide sector of AB1's launch direction (from -180 deg), the flown row with
    the fastest AB1 launch; in the order of direction. Sectors no pair reaches are absent."""
    _check_sector(sector_rad)
    best: dict[int, SweepRow] = {}
    for row in rows:
        if not row.ok:
            continue
        key = math.floor((row.release.ab1.direction_rad + math.pi) / sector_rad)
        if key not in best or row.release.ab1.speed_m_s > best[key].release.ab1.speed_m_s:
            best[key] = row
    return tuple(best[k] for k in sorted(best))


def _check_sector(sector_rad: float) -> None:
    if not sector_rad > 0.0:
        raise InputError(f"--sector must be above 0 deg (got {math.degrees(sector_rad):g})")


def reachable_set(
    flyer: PairFlyer,
    step_rad: float,
    sector_rad: float,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    on_row: Callable[[SweepRow], None] | None = None,
) -> Reach:
    """Fly the whole grid (start and release angles `step_rad` apart) with `flyer` (its mode:
    `max` for what the servo limits allow) and reduce it to the envelope of `sector_rad` sectors."""
    _check_sector(sector_rad)
    rows = run_sweep(flyer, reach_points(flyer.model, step_rad), workers=workers,
                     scheduler=scheduler, on_row=on_row)
    return Reach(tuple(rows), envelope(rows, sector_rad))


def write_reach(reach: Reach, flyer: PairFlyer, out: Path, *, step_deg: float, sector_deg: float) -> list[Path]:
    """reach.csv / reach.md (the envelope), reach_grid.csv (every pair) and reach.png (polar plot)."""
    from hopplan.figures.sweep import reach_plot

    problem = flyer.problem
    what = f"{flyer.mode} mode, grid step {step_deg:g} deg"
    title = (f"{problem.name}: reachable set, {what}: fastest launch per {sector_deg:g} deg sector of "
             "AB1's launch direction")
    paths = [out / name for name in REACH_FILES]
    write_csv(reach.envelope, paths[0])
    notes = [f"Problem file: {problem.label}.", flyer.describe(), "", *summary_lines(reach)]
    write_markdown(reach.envelope, paths[1], title=title, notes=notes)
    write_csv(reach.rows, paths[2])
    reach_plot(reach.rows, reach.envelope, math.radians(sector_deg), paths[3],
               title=f"Reachable set of {problem.name}\n{what}")
    return paths


def summary_lines(reach: Reach) -> list[str]:
    """A few sentences a person reads first: how many pairs flew, the fastest launch."""
    flown = sum(r.ok for r in reach.rows)
    lines = [f"{flown} of {len(reach.rows)} (start, release) pairs inside the q4 joint limits "
             "could be flown."]
    if reach.envelope:
        top = max(reach.envelope, key=lambda r: r.release.ab1.speed_m_s)
        c = top.columns()
        lines.append(
            f"Fastest: AB1 {c['ab1_speed']:.4f} m/s toward {c['ab1_direction_deg']:.1f} deg, AB2 "
            f"{c['ab2_speed']:.4f} m/s toward {c['ab2_direction_deg']:.1f} deg "
            f"(SA {c['start_angle_deg']:g} deg, RA {c['release_angle_deg']:g} deg). "
            "Any slower launch in a row's direction is reachable too, with a slower toss; "
            "sectors with no row are not reached by any pair of the grid."
        )
    return lines
