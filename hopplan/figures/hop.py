"""Figures for people: the ghost plot (paper Fig. 8), momentum (Fig. 9), the joint over time.

Every figure has labelled axes with units, a legend and a title, and is written
whole (atomically) as PNG. Link shapes are drawn from the model's geometry.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np
import pinocchio as pin

from hopplan import model as M
from hopplan.io.output import atomic_path
from hopplan.problem import Problem

COLORS = {"L1": "tab:red", "L2": "tab:green", "L3": "tab:purple", "L4": "tab:blue"}
LABELS = {"L1": "AB1 body", "L2": "AB1 arm", "L3": "AB2 arm", "L4": "AB2 body"}


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (imported here, so start-up stays fast)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save(fig, path: Path) -> None:
    """Write a figure atomically and close it."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
    pyplot().close(fig)


@functools.cache
def _vehicle_chains(problem: Problem) -> tuple[tuple[M.Chain, pin.Data], tuple[M.Chain, pin.Data]]:
    """AB1 (L1-L2 on q4) and AB2 (L3-L4 on q6) as chains, with their data; built once per problem."""
    model = M.model_of(problem)
    ab1 = model.chain(M.VEHICLES["AB1"], ("q4",))
    ab2 = model.chain(M.VEHICLES["AB2"], ("q6",))
    return (ab1, ab1.data()), (ab2, ab2.data())


def link_poses_at(problem: Problem, cols: dict[str, np.ndarray], k: int) -> dict[str, tuple[float, float, float]]:
    """All four link poses at sample k, from the body poses and joint angles (the model's geometry)."""
    (ab1, d1), (ab2, d2) = _vehicle_chains(problem)
    q4 = cols["q4"][k] if "q4" in cols and np.isfinite(cols["q4"][k]) else cols["q4_cmd"][k]
    poses = M.link_poses(ab1, d1, M.configuration(cols["ab1_x"][k], cols["ab1_y"][k], cols["ab1_theta"][k], [q4]))
    q6 = cols["q6"][k] if "q6" in cols else problem.joints.q6.initial
    # AB2's chain is rooted at L3: find the L3 pose that puts L4 where the recording has it.
    rel = M.link_poses(ab2, d2, M.configuration(0.0, 0.0, 0.0, [q6]))["L4"]
    th3 = cols["ab2_theta"][k] - rel[2]
    c, s = math.cos(th3), math.sin(th3)
    x3 = cols["ab2_x"][k] - (c * rel[0] - s * rel[1])
    y3 = cols["ab2_y"][k] - (s * rel[0] + c * rel[1])
    poses.update(M.link_poses(ab2, d2, M.configuration(x3, y3, th3, [q6])))
    return poses


def draw_links(ax, problem: Problem, poses: dict, alpha: float, label: bool) -> None:
    """Draw each link as its rectangle (and each body's bracket to its joint) at the given poses."""
    from matplotlib.patches import Rectangle
    from matplotlib.transforms import Affine2D

    arms = M.model_of(problem).anchors
    for name, (x, y, th) in poses.items():
        spec = getattr(problem.links, name)
        if name in M.BODY_LINK.values():  # the mounting bracket from the body to its joint
            joint = next(a for a in arms[name] if a is not None)
            c, s = math.cos(th), math.sin(th)
            ax.plot([x, x + c * joint[0] - s * joint[1]], [y, y + s * joint[0] + c * joint[1]],
                    color=COLORS[name], alpha=alpha, lw=1.0)
        w = spec.width_m or spec.length_m
        rect = Rectangle((-spec.length_m / 2, -w / 2), spec.length_m, w, fill=False,
                         edgecolor=COLORS[name], alpha=alpha, lw=1.2,
                         label=LABELS[name] if label else None)
        rect.set_transform(Affine2D().rotate(th).translate(x, y) + ax.transData)
        ax.add_patch(rect)


def ghost_plot(problem: Problem, cols: dict[str, np.ndarray], path: Path, *, title: str,
               release_time_s: float | None = None, ghosts: int = 6) -> None:
    """Both vehicles drawn at intervals, body CoM paths dashed, the system CoM marked (Fig. 8)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    t = cols["t"]
    for i, k in enumerate(np.linspace(0, len(t) - 1, ghosts).round().astype(int)):
        draw_links(ax, problem, link_poses_at(problem, cols, k), 0.25 + 0.75 * (i in (0, ghosts - 1)),
                    label=i == 0)
    ax.plot(cols["ab1_x"], cols["ab1_y"], "--", color=COLORS["L1"], lw=1, label="AB1 body CoM path")
    ax.plot(cols["ab2_x"], cols["ab2_y"], "--", color=COLORS["L4"], lw=1, label="AB2 body CoM path")
    if "com_x" in cols:
        ax.plot(cols["com_x"], cols["com_y"], "k-", lw=1, label="system CoM path")
        ax.plot(cols["com_x"][0], cols["com_y"][0], "kx", ms=10, mew=2, label="system CoM at start")
    if release_time_s is not None:
        k = int(np.searchsorted(t, release_time_s))
        k = min(k, len(t) - 1)
        ax.plot([cols["ab1_x"][k], cols["ab2_x"][k]], [cols["ab1_y"][k], cols["ab2_y"][k]], "o",
                color="k", mfc="none", label=f"release, t = {release_time_s:.3f} s")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m] (table frame)")
    ax.set_ylabel("y [m] (table frame)")
    ax.set_title(f"{title}\nghosts every {t[-1] / max(ghosts - 1, 1):.2f} s")
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)
    save(fig, path)


def momentum_plot(problem: Problem, cols: dict[str, np.ndarray], path: Path, *, title: str) -> None:
    """Linear and angular momentum of each vehicle and of the system over time (Fig. 9)."""
    from hopplan.results import link_momenta

    plt = pyplot()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    t = cols["t"]
    px, py, lz = link_momenta(M.model_of(problem), cols)
    for vehicle, links in M.VEHICLES.items():
        idx = [M.LINKS.index(n) for n in links]
        c = COLORS[M.BODY_LINK[vehicle]]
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
        ax.legend(fontsize=8, ncol=3)
        ax.grid(alpha=0.3)
    a1.set_title(title)
    save(fig, path)


def joint_plot(series: dict[str, dict[str, np.ndarray]], path: Path, *, title: str,
               release_time_s: float | None = None, until_s: float | None = None) -> None:
    """q4 angle [deg], rate [deg/s] and torque [N m] over time, one line per named series.

    `until_s` limits the time axis (the joint's motion is over long before the coast ends).
    `series` maps a label ("commanded", "simulated", ...) to columns t, q4, q4dot and
    optionally tau4 (radians inside, plotted in degrees).
    """
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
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
        ax.legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    if until_s is not None:
        axes[-1].set_xlim(left=0.0, right=until_s)
    axes[0].set_title(title)
    save(fig, path)
