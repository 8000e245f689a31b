"""Figures of one hop for people: the ghost plot (paper Fig. 8), momentum (Fig. 9), the joint over time.

Drawn with matplotlib's object-oriented API on the Agg canvas (`new_figure`): no pyplot,
no GUI, no global figure state, and matplotlib is imported only when a figure is made,
so the command line starts fast. Every figure has labelled axes with units, a legend
and a title, and is written whole (atomically) as PNG. The links are drawn from the
model's geometry (frames as in docs/physics.md), as collections: one artist for all
the link outlines of a figure, one for the bodies' mounting brackets.
"""

from __future__ import annotations

import contextlib
import functools
import io
import math
import textwrap
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hopplan.io.output import atomic_path
from hopplan.names import BODY_LINK, LINKS, VEHICLES

if TYPE_CHECKING:
    import pinocchio as pin
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from hopplan.model import Chain, HopModel

COLORS = {"L1": "tab:red", "L2": "tab:green", "L3": "tab:purple", "L4": "tab:blue"}
LABELS = {"L1": "AB1 body", "L2": "AB1 arm", "L3": "AB2 arm", "L4": "AB2 body"}
DPI = 110
Poses = dict[str, tuple[float, float, float]]  # link -> (x [m], y [m], theta [rad]) of its CoM frame


def new_figure(width_in: float, height_in: float, title: str, *, dpi: float = DPI, title_pt: float = 12.0,
               above_in: float = 0.15, left_in: float = 0.8, right_in: float = 0.2, bottom_in: float = 0.6,
               hspace: float | None = None) -> Figure:
    """An empty figure on the Agg canvas: its title on top, fixed margins [in] around its subplots.

    The title's lines are wrapped to the figure's width and the top margin is made to
    hold them, plus `above_in` for what the axes put above themselves (a panel title,
    a polar plot's labels). Fixed margins rather than a layout engine or a tight bounding
    box: those draw the figure once more to measure it, which doubled the time of every
    figure.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=dpi)
    FigureCanvasAgg(fig)
    chars = max(20, int((width_in - 0.4) * 72 / (0.55 * title_pt)))  # DejaVu Sans: about 0.55 em a character
    lines = [part for line in title.split("\n") for part in (textwrap.wrap(line, chars) or [""])]
    top_in = 0.1 + len(lines) * 1.25 * title_pt / 72 + above_in
    fig.suptitle("\n".join(lines), fontsize=title_pt, y=1 - 0.08 / height_in, va="top")
    fig.subplots_adjust(left=left_in / width_in, right=1 - right_in / width_in, bottom=bottom_in / height_in,
                        top=1 - top_in / height_in, hspace=hspace)
    return fig


_rendered: dict[Path, bytes] | None = None  # while `rendering`: save keeps the PNGs here


@contextlib.contextmanager
def rendering() -> Iterator[dict[Path, bytes]]:
    """Within this block `save` writes no file: it keeps each figure's PNG bytes by path (figures.worker)."""
    global _rendered
    outer, _rendered = _rendered, {}
    try:
        yield _rendered
    finally:
        _rendered = outer


def save(fig: Figure, path: Path) -> None:
    """Write a figure as PNG, atomically (a reader never sees half a file); kept in memory while `rendering`."""
    if _rendered is not None:
        buf = io.BytesIO()
        fig.savefig(buf, dpi=fig.dpi, format="png")
        _rendered[Path(path)] = buf.getvalue()
        return
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=fig.dpi, format="png")


@functools.cache
def _data(chain: Chain) -> pin.Data:
    """One Pinocchio workspace per chain (chains are kept by their model, so this is per model)."""
    return chain.data()


def link_poses_at(model: HopModel, cols: dict[str, np.ndarray], k: int) -> Poses:
    """All four link poses at sample k, from the body poses and joint angles (the model's geometry)."""
    from hopplan import model as M

    ab1 = model.chain(VEHICLES["AB1"], ("q4",))
    ab2 = model.chain(VEHICLES["AB2"], ("q6",))
    q4 = cols["q4"][k] if "q4" in cols and np.isfinite(cols["q4"][k]) else cols["q4_cmd"][k]
    poses = M.link_poses(ab1, _data(ab1),
                         M.configuration(cols["ab1_x"][k], cols["ab1_y"][k], cols["ab1_theta"][k], [q4]))
    q6 = cols["q6"][k] if "q6" in cols else model.problem.joints.q6.initial
    # AB2's chain is rooted at L3: find the L3 pose that puts L4 where the recording has it.
    rel = M.link_poses(ab2, _data(ab2), M.configuration(0.0, 0.0, 0.0, [q6]))["L4"]
    th3 = cols["ab2_theta"][k] - rel[2]
    c, s = math.cos(th3), math.sin(th3)
    x3 = cols["ab2_x"][k] - (c * rel[0] - s * rel[1])
    y3 = cols["ab2_y"][k] - (s * rel[0] + c * rel[1])
    poses.update(M.link_poses(ab2, _data(ab2), M.configuration(x3, y3, th3, [q6])))
    return poses


def _in_table(pose: tuple[float, float, float], local_xy: np.ndarray) -> np.ndarray:
    """Points given in a link's frame (rows of local_xy [m]) in the table frame [m]."""
    x, y, th = pose
    c, s = math.cos(th), math.sin(th)
    return local_xy @ np.array([[c, s], [-s, c]]) + (x, y)


@dataclass(frozen=True)
class Shapes:
    """What the figures draw of a model's links, by link: length and width [m], and the joint anchors
    (`HopModel`'s fields of those names, which `Links` reads of either). Sent to the figure worker in
    place of the model, so that it draws without Pinocchio."""

    length: dict[str, float]
    width: dict[str, float]
    anchors: dict[str, tuple[np.ndarray | None, np.ndarray | None]]

    @classmethod
    def of(cls, model: HopModel) -> Shapes:
        """The shapes of `model`'s links."""
        return cls(dict(model.length), dict(model.width), dict(model.anchors))


class Links:
    """Link outlines (each link's rectangle about its CoM) and the bodies' brackets to their joint.

    Two collections on one axes, whatever the number of links and instants shown: the
    ghost plot shows every ghost at once, an animation moves them with `show` each frame.
    """

    def __init__(self, ax: Axes, model: HopModel | Shapes, *, animated: bool = False) -> None:
        from matplotlib.collections import LineCollection, PolyCollection

        self.outlines = PolyCollection([], closed=True, facecolors="none", linewidths=1.2, animated=animated)
        self.brackets = LineCollection([], linewidths=1.0, animated=animated)
        ax.add_collection(self.outlines, autolim=False)
        ax.add_collection(self.brackets, autolim=False)
        self._corners = {n: np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (model.length[n] / 2, model.width[n] / 2)
                         for n in LINKS}
        # Each body's joint, in its own frame: the end of the bracket drawn from its CoM.
        self._joint = {body: next(a for a in model.anchors[body] if a is not None) for body in BODY_LINK.values()}

    def show(self, frames: Sequence[tuple[Poses, float]]) -> None:
        """Draw the links at each (poses, opacity) of `frames` (and nothing else)."""
        from matplotlib.colors import to_rgba

        outlines, outline_colors, brackets, bracket_colors = [], [], [], []
        for poses, alpha in frames:
            for name, pose in poses.items():
                color = to_rgba(COLORS[name], alpha)
                outlines.append(_in_table(pose, self._corners[name]))
                outline_colors.append(color)
                if name in self._joint:
                    brackets.append(_in_table(pose, np.array([[0.0, 0.0], self._joint[name]])))
                    bracket_colors.append(color)
        self.outlines.set_verts(outlines)
        self.outlines.set_edgecolor(outline_colors)
        self.brackets.set_segments(brackets)
        self.brackets.set_color(bracket_colors)

    def extent(self) -> np.ndarray:
        """Every drawn corner and bracket end [m], as rows (x, y): what the axis limits must hold."""
        points = [p.vertices for p in self.outlines.get_paths()] + [s for s in self.brackets.get_segments()]
        return np.concatenate(points) if points else np.empty((0, 2))

    @staticmethod
    def legend_handles(names: Sequence[str]) -> list:
        """Legend entries for the named links (a collection carries no per-link label)."""
        from matplotlib.patches import Patch

        return [Patch(fill=False, edgecolor=COLORS[n], label=LABELS[n]) for n in names]


def ghosts(model: HopModel, cols: dict[str, np.ndarray], count: int = 6) -> list[tuple[Poses, float]]:
    """The ghost plot's frames: the link poses at `count` evenly spaced samples and their opacity
    (the first and last solid)."""
    instants = np.linspace(0, len(cols["t"]) - 1, count).round().astype(int)
    return [(link_poses_at(model, cols, k), 0.25 + 0.75 * (i in (0, count - 1))) for i, k in enumerate(instants)]


def ghost_plot(shapes: Shapes, frames: list[tuple[Poses, float]], cols: dict[str, np.ndarray], path: Path, *,
               title: str, release_time_s: float | None = None,
               place_xy: tuple[float, float] | None = None) -> None:
    """Both vehicles drawn at intervals (`ghosts`), body CoM paths dashed, the system CoM marked (Fig. 8);
    `place_xy` [m]: the table point a plan to a place aims AB1's CoM at, marked too."""
    t = cols["t"]
    fig = new_figure(7, 6, f"{title}\nghosts every {t[-1] / max(len(frames) - 1, 1):.2f} s")
    ax = fig.add_subplot()
    links = Links(ax, shapes)
    links.show(frames)
    ax.update_datalim(links.extent())
    ax.plot(cols["ab1_x"], cols["ab1_y"], "--", color=COLORS["L1"], lw=1, label="AB1 body CoM path")
    ax.plot(cols["ab2_x"], cols["ab2_y"], "--", color=COLORS["L4"], lw=1, label="AB2 body CoM path")
    if "com_x" in cols:
        ax.plot(cols["com_x"], cols["com_y"], "k-", lw=1, label="system CoM path")
        ax.plot(cols["com_x"][0], cols["com_y"][0], "kx", ms=10, mew=2, label="system CoM at start")
    if release_time_s is not None:
        k = min(int(np.searchsorted(t, release_time_s)), len(t) - 1)
        ax.plot([cols["ab1_x"][k], cols["ab2_x"][k]], [cols["ab1_y"][k], cols["ab2_y"][k]], "o",
                color="k", mfc="none", label=f"release, t = {release_time_s:.3f} s")
    if place_xy is not None:
        ax.plot(*place_xy, "*", color=COLORS["L1"], ms=14, mec="k",
                label=f"AB1's target point ({place_xy[0]:g}, {place_xy[1]:g}) m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (table frame)")
    ax.set_ylabel("y [m] (table frame)")
    ax.legend(handles=Links.legend_handles(list(frames[0][0])) + ax.get_legend_handles_labels()[0],
              loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, path)


def momentum_plot(t: np.ndarray, momenta: tuple[np.ndarray, np.ndarray, np.ndarray], path: Path, *,
                  title: str) -> None:
    """Linear and angular momentum of each vehicle and of the system over time [s] (Fig. 9), from each
    link's momenta (results.link_momenta: px, py [N s] and lz [N m s], each (4, N) in L1..L4 order)."""
    fig = new_figure(7, 6, title, left_in=1.0, hspace=0.25)
    a1, a2 = fig.subplots(2, 1, sharex=True)
    px, py, lz = momenta
    for vehicle, links in VEHICLES.items():
        idx = [LINKS.index(n) for n in links]
        c = COLORS[BODY_LINK[vehicle]]
        a1.plot(t, px[idx].sum(axis=0), "-", color=c, label=f"{vehicle} p_x")
        a1.plot(t, py[idx].sum(axis=0), ":", color=c, label=f"{vehicle} p_y")
        a2.plot(t, lz[idx].sum(axis=0), "-", color=c, label=f"{vehicle}")
    a1.plot(t, px.sum(axis=0), "k-", label="system p_x")
    a1.plot(t, py.sum(axis=0), "k--", label="system p_y")
    a2.plot(t, lz.sum(axis=0), "k-", label="system")
    a1.set_ylabel("linear momentum [N s]")
    a2.set_ylabel("angular momentum about\nthe table origin [N m s]")
    a2.set_xlabel("time [s]")
    for ax in (a1, a2):
        ax.legend(fontsize=8, ncol=3, loc="best")
        ax.grid(alpha=0.3)
    save(fig, path)


def joint_plot(series: dict[str, dict[str, np.ndarray]], path: Path, *, title: str,
               release_time_s: float | None = None, until_s: float | None = None) -> None:
    """q4 angle [deg], rate [deg/s] and torque [N m] over time, one line per named series.

    `until_s` limits the time axis (the joint's motion is over long before the coast ends).
    `series` maps a label ("commanded", "simulated", ...) to columns t, q4, q4dot and
    optionally tau4 (radians inside, plotted in degrees).
    """
    fig = new_figure(7, 7, title, hspace=0.15)
    axes = fig.subplots(3, 1, sharex=True)
    for k, (label, s) in enumerate(series.items()):
        color = f"C{k}"  # one colour per series in all three panels
        axes[0].plot(s["t"], np.degrees(s["q4"]), color=color, label=label)
        axes[1].plot(s["t"], np.degrees(s["q4dot"]), color=color, label=label)
        if "tau4" in s:
            axes[2].plot(s["t"], s["tau4"], color=color, label=label)
    for ax, ylabel in zip(axes, ("q4 [deg]", "q4 rate [deg/s]", "q4 torque [N m]")):
        if release_time_s is not None:
            ax.axvline(release_time_s, color="k", ls=":", lw=1, label="release")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="best")
    axes[-1].set_xlabel("time [s]")
    if until_s is not None:
        axes[-1].set_xlim(left=0.0, right=until_s)
    save(fig, path)
