"""Figures of a sweep: launch speed vs release angle (paper Fig. 11), launch direction
arrows per release angle (Fig. 13), and the reachable set as a polar plot.

Same conventions as hopplan.figures.hop: AB1 in L1's colour, AB2 in L4's, labelled axes with
units, a legend and a title, written whole (atomically) as PNG.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from hopplan.figures import hop
from hopplan.sweep import SweepRow

VEHICLE_COLORS = {"AB1": hop.COLORS["L1"], "AB2": hop.COLORS["L4"]}
START_STYLES = ("o-", "s--", "^:", "D-.", "v-", "P--")
LABELLED_ARROWS = 12  # name each arrow's release angle up to this many rows


def _by_start(rows: Sequence[SweepRow]) -> dict[float, list[SweepRow]]:
    groups: dict[float, list[SweepRow]] = {}
    for row in rows:
        if row.ok:
            groups.setdefault(row.point.start_rad, []).append(row)
    return groups


def _no_rows_note(ax, rows: Sequence[SweepRow]) -> None:
    """Say so on the figure where no pair could be flown (the table has the reasons)."""
    if not any(row.ok for row in rows):
        ax.text(0.5, 0.5, "no pair of this sweep could be flown (see the table's status)", ha="center",
                va="center", transform=ax.transAxes)


def speed_plot(rows: Sequence[SweepRow], path: Path, *, title: str) -> None:
    """Each vehicle's launch speed and the relative speed [m/s] vs release angle [deg] (Fig. 11)."""
    fig = hop.new_figure(7, 5, title)
    ax = fig.add_subplot()
    for k, (start, group) in enumerate(sorted(_by_start(rows).items())):
        group = sorted(group, key=lambda r: r.point.release_rad)
        ra = [math.degrees(r.point.release_rad) for r in group]
        style = START_STYLES[k % len(START_STYLES)]
        sa = f"SA {math.degrees(start):g} deg"
        ax.plot(ra, [r.release.ab1.speed_m_s for r in group], style, color=VEHICLE_COLORS["AB1"],
                ms=4, label=f"AB1, {sa}")
        ax.plot(ra, [r.release.ab2.speed_m_s for r in group], style, color=VEHICLE_COLORS["AB2"],
                ms=4, mfc="none", label=f"AB2, {sa}")
        ax.plot(ra, [r.columns()["relative_speed"] for r in group], style, color="k", ms=3, lw=0.8,
                label=f"relative, {sa}")
    _no_rows_note(ax, rows)
    released = {math.degrees(r.point.release_rad) for r in rows if r.ok}
    if len(released) == 1:  # one release angle: a readable axis around it
        ax.set_xlim(min(released) - 5.0, min(released) + 5.0)
    top = max((r.columns()["relative_speed"] for r in rows if r.ok), default=0.0)
    ax.set_ylim(0.0, 1.1 * top if top > 0 else None)
    ax.set_xlabel("release angle RA [deg]")
    ax.set_ylabel("launch speed [m/s]")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8, loc="best")
    hop.save(fig, path)


def direction_plot(rows: Sequence[SweepRow], path: Path, *, title: str) -> None:
    """Each vehicle's launch velocity as an arrow from the origin, coloured by release angle (Fig. 13)."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig = hop.new_figure(7, 6, title, right_in=0.6)
    ax = fig.add_subplot()
    done = [row for row in rows if row.ok]
    ras = [math.degrees(r.point.release_rad) for r in done]
    norm = Normalize(min(ras, default=0.0), max(ras, default=1.0) + (len(set(ras)) < 2))
    cmap = colormaps["viridis"]
    several_starts = len({r.point.start_rad for r in done}) > 1
    for row, ra in zip(done, ras, strict=True):
        color = cmap(norm(ra))
        for vehicle, launch, ls in (("AB1", row.release.ab1, "-"), ("AB2", row.release.ab2, "--")):
            vx, vy = (float(v) for v in launch.velocity_m_s)
            ax.plot([0.0, vx], [0.0, vy], ls, color=color, lw=1.2)
            ax.annotate("", xy=(vx, vy), xytext=(0.0, 0.0),
                        arrowprops={"arrowstyle": "->", "color": color, "lw": 1.2})
            if len(done) <= LABELLED_ARROWS:
                sa = f"SA {math.degrees(row.point.start_rad):g}, " if several_starts else ""
                ax.annotate(f"{vehicle} {sa}RA {ra:g} deg", (vx, vy), fontsize=7,
                            xytext=(3, 3), textcoords="offset points")
    ax.plot([], [], "-", color="grey", label="AB1 launch velocity")
    ax.plot([], [], "--", color="grey", label="AB2 launch velocity")
    ax.plot([0.0], [0.0], "k+", ms=10, label="origin (stack at rest)")
    if done:
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="release angle RA [deg]")
    _no_rows_note(ax, rows)
    if len(done) <= LABELLED_ARROWS:
        ax.margins(x=0.4, y=0.1)  # room inside the axes for the labels right of the arrow heads
    ax.set_aspect("equal", adjustable="box")  # the margins stay; the box takes the data's shape
    ax.set_xlabel("v_x [m/s] (table frame)")
    ax.set_ylabel("v_y [m/s] (table frame)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best")
    hop.save(fig, path)


def reach_plot(rows: Sequence[SweepRow], envelope: Sequence[SweepRow], sector_rad: float, path: Path, *,
               title: str) -> None:
    """Polar plot of launch direction [deg] and speed [m/s]: every flown pair as a dot, and per
    vehicle the reachable set as wedges (up to the fastest pair of each direction sector)."""
    fig = hop.new_figure(7, 7.5, title, above_in=0.35, left_in=0.5, right_in=0.5, bottom_in=1.2)
    ax = fig.add_subplot(projection="polar")
    done = [r for r in rows if r.ok]
    for vehicle in ("AB1", "AB2"):
        key = vehicle.lower()
        color = VEHICLE_COLORS[vehicle]
        tops = [getattr(r.release, key) for r in envelope]
        # AB1's sectors start at -180 deg; AB2 leaves the opposite way, so its wedges are AB1's turned by pi.
        turn = 0.0 if vehicle == "AB1" else math.pi
        centres = [(math.floor((r.release.ab1.direction_rad + math.pi) / sector_rad) + 0.5) * sector_rad
                   - math.pi + turn for r in envelope]
        ax.bar(centres, [t.speed_m_s for t in tops], width=sector_rad, color=color, alpha=0.25,
               edgecolor=color, lw=0.8, label=f"{vehicle}: reachable (up to the fastest pair per sector)")
        ax.plot([getattr(r.release, key).direction_rad for r in done],
                [getattr(r.release, key).speed_m_s for r in done], ".", color=color, ms=3,
                label=f"{vehicle}: each (start, release) pair")
    _no_rows_note(ax, rows)
    ax.set_xlabel("launch direction [deg] (table frame); radius: launch speed [m/s]")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.08), ncol=2)
    hop.save(fig, path)
