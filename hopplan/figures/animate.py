"""Animations of a hop: both vehicles with their arms moving, CoM paths, the release marked.

Frames are drawn from recording-format columns with the model's geometry
(hop.link_poses_at, hop.Links), so a simulated hop, a testbed recording and a
refit model are animated alike. Like every figure here they are drawn on the
Agg canvas without pyplot, and only the moving artists are redrawn per frame.
The run is time-lapsed into a few seconds at FPS frames per second so that
`--animate` stays quick; the frame nearest the release instant is always among
those drawn. A `.gif` path is written with Pillow; an `.mp4` path with ffmpeg
where ffmpeg exists, otherwise as a GIF beside it. Every file is written whole
(atomically).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hopplan.errors import InputError
from hopplan.figures import hop
from hopplan.io.output import atomic_path
from hopplan.io.recording import POSE_COLUMNS

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from hopplan.model import HopModel

FPS = 12
MAX_FRAMES = 60  # 5 s of animation at FPS
DPI = 80


def frame_times(t0_s: float, t1_s: float, release_time_s: float | None,
                max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Frame times [s]: the toss (start to release) gets a quarter of the frames, the coast the rest.

    The toss is short and is what the hop is about, so it is played slower than the coast;
    the release instant is a frame of its own. Without a release inside the run, frames
    are evenly spaced.
    """
    if release_time_s is None or not t0_s < release_time_s < t1_s:
        return np.linspace(t0_s, t1_s, max_frames)
    n_toss = max(max_frames // 4, 2)
    toss = np.linspace(t0_s, release_time_s, n_toss)
    coast = np.linspace(release_time_s, t1_s, max_frames - n_toss + 1)[1:]
    return np.concatenate([toss, coast])


def speed_label(times: np.ndarray, release_time_s: float | None) -> str:
    """How much faster than real time the frames play, per phase (at FPS)."""
    def rate(a: np.ndarray) -> str:
        return f"{(a[-1] - a[0]) * FPS / max(len(a) - 1, 1):.2g}x"

    if release_time_s is None or not times[0] < release_time_s < times[-1]:
        return f"played at {rate(times)} real time"
    k = int(np.searchsorted(times, release_time_s))
    return f"toss played at {rate(times[: k + 1])}, coast at {rate(times[k:])} real time"


def _sample_at(cols: dict[str, np.ndarray], time_s: float) -> int:
    """Index of the sample nearest `time_s` that has both body poses (skips dropped samples)."""
    ok = np.all([np.isfinite(cols[c]) for c in POSE_COLUMNS], axis=0)
    idx = np.flatnonzero(ok)
    if idx.size == 0:
        raise InputError("nothing to animate: no sample has both vehicles' poses")
    return int(idx[np.argmin(np.abs(cols["t"][idx] - time_s))])


def _joint_known(cols: dict[str, np.ndarray], k: int) -> bool:
    return any(c in cols and np.isfinite(cols[c][k]) for c in ("q4", "q4_cmd"))


def poses_at(model: HopModel, cols: dict[str, np.ndarray], k: int) -> hop.Poses:
    """Link poses at sample k: all four links where q4 is known, else the two bodies only."""
    if _joint_known(cols, k):
        return hop.link_poses_at(model, cols, k)
    return {"L1": (cols["ab1_x"][k], cols["ab1_y"][k], cols["ab1_theta"][k]),
            "L4": (cols["ab2_x"][k], cols["ab2_y"][k], cols["ab2_theta"][k])}


@dataclass(frozen=True)
class _Panel:
    """One animated view: its columns, the sample shown in each frame, the poses there."""

    label: str
    cols: dict[str, np.ndarray]
    samples: list[int]
    poses: list[hop.Poses]


def _panel(model: HopModel, label: str, cols: dict[str, np.ndarray], times: np.ndarray) -> _Panel:
    samples = [_sample_at(cols, s) for s in times]
    return _Panel(label, cols, samples, [poses_at(model, cols, k) for k in samples])


def _limits(model: HopModel, panels: list[_Panel]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits that hold every drawn link (its half-length around its CoM) and every path."""
    reach = max(model.length.values()) / 2
    xs, ys = [], []
    for p in panels:
        for poses in p.poses:
            xs += [v[0] for v in poses.values()]
            ys += [v[1] for v in poses.values()]
        for v in ("ab1", "ab2"):
            xs += list(p.cols[f"{v}_x"][np.isfinite(p.cols[f"{v}_x"])])
            ys += list(p.cols[f"{v}_y"][np.isfinite(p.cols[f"{v}_y"])])
    pad = reach * 1.2
    x0, x1, y0, y1 = min(xs) - pad, max(xs) + pad, min(ys) - pad, max(ys) + pad
    # Equal scale: widen the shorter side around its centre.
    half = max(x1 - x0, y1 - y0) / 2
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    return (cx - half, cx + half), (cy - half, cy + half)


def _static(ax: Axes, panel: _Panel, release_time_s: float | None, limits) -> None:
    """What does not move: the full CoM paths (faint), the release positions, axes and labels."""
    c = panel.cols
    for v, link in (("ab1", "L1"), ("ab2", "L4")):
        ax.plot(c[f"{v}_x"], c[f"{v}_y"], ":", color=hop.COLORS[link], lw=0.8, alpha=0.5)
    if "com_x" in c:
        ax.plot(c["com_x"], c["com_y"], "k-", lw=0.8, alpha=0.4, label="system CoM path")
    if release_time_s is not None and c["t"][0] <= release_time_s <= c["t"][-1]:
        k = _sample_at(c, release_time_s)
        ax.plot([c["ab1_x"][k], c["ab2_x"][k]], [c["ab1_y"][k], c["ab2_y"][k]], "o", color="k",
                mfc="none", ms=8, label=f"body CoMs at release, t = {release_time_s:.3f} s")
    ax.set_xlim(*limits[0])
    ax.set_ylim(*limits[1])
    ax.set_aspect("equal")  # square limits, so the box shrinks inside its slot, never past the labels
    ax.set_xlabel("x [m] (table frame)")
    ax.set_ylabel("y [m] (table frame)")
    ax.set_title(panel.label, fontsize=10)
    ax.grid(alpha=0.3)


class _Moving:
    """The moving part of one panel (links, CoM trails up to now, a clock), drawn over a cached background."""

    def __init__(self, ax: Axes, model: HopModel, panel: _Panel, release_time_s: float | None) -> None:
        self.ax, self.panel, self.release = ax, panel, release_time_s
        self.links = hop.Links(ax, model, animated=True)
        self.trails = {v: ax.plot([], [], "-", color=hop.COLORS[link], lw=1.4, animated=True)[0]
                       for v, link in (("ab1", "L1"), ("ab2", "L4"))}
        self.clock = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9,
                             family="monospace", animated=True)

    def draw(self, i: int) -> None:
        """Move everything to frame i and draw it onto the canvas (the background restored before)."""
        self.links.show([(self.panel.poses[i], 1.0)])
        k = self.panel.samples[i]
        c = self.panel.cols
        for v, line in self.trails.items():
            line.set_data(c[f"{v}_x"][: k + 1], c[f"{v}_y"][: k + 1])
        t = c["t"][k]
        phase = "" if self.release is None else ("  toss" if t < self.release else "  coast")
        self.clock.set_text(f"t = {t:6.2f} s{phase}")
        for artist in (self.links.outlines, self.links.brackets, *self.trails.values(), self.clock):
            self.ax.draw_artist(artist)


def _legend(ax: Axes, panel: _Panel) -> None:
    """Legend from proxies (the moving artists are redrawn each frame, so they cannot carry it)."""
    from matplotlib.lines import Line2D

    handles = hop.Links.legend_handles(list(panel.poses[0]))
    handles += [Line2D([], [], color=hop.COLORS[link], lw=1.4, label=f"{v} body CoM path")
                for v, link in (("AB1", "L1"), ("AB2", "L4"))]
    handles += ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="lower right", fontsize=7)


def _writer(path: Path):
    """A writer that takes each frame from the canvas as drawn (no full redraw per frame)."""
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from PIL import Image

    class GifFrames(PillowWriter):
        def grab_frame(self, **savefig_kwargs) -> None:
            rgb = Image.fromarray(np.asarray(self.fig.canvas.buffer_rgba())).convert("RGB")
            self._frames.append(rgb.quantize(colors=64, method=Image.Quantize.FASTOCTREE))  # fast, small

    class Mp4Frames(FFMpegWriter):
        def grab_frame(self, **savefig_kwargs) -> None:
            self._proc.stdin.write(self.fig.canvas.buffer_rgba())

    return Mp4Frames(fps=FPS) if path.suffix.lower() == ".mp4" else GifFrames(fps=FPS)


def _render(model: HopModel, panels: list[_Panel], path: Path, title: str, speed: str,
            release_time_s: float | None) -> Path:
    """Draw the panels' frames side by side and write them to `path`; return the path written."""
    from matplotlib.animation import FFMpegWriter

    path = Path(path)
    if path.suffix.lower() not in (".gif", ".mp4"):
        raise InputError(f"{path}: an animation is written as .gif or .mp4, not {path.suffix or 'no suffix'}")
    if path.suffix.lower() == ".mp4" and not FFMpegWriter.isAvailable():
        path = path.with_suffix(".gif")  # no ffmpeg here: the GIF is what can be written
    limits = _limits(model, panels)
    # Fixed margins [in] (no layout engine: the layout must not change between frames).
    fig = hop.new_figure(5.0 * len(panels), 5.6, f"{title}\n{speed}", dpi=DPI, title_pt=10, above_in=0.25,
                         left_in=0.7, right_in=0.15, bottom_in=0.55)
    fig.subplotpars.update(wspace=0.25)
    axes = fig.subplots(1, len(panels), squeeze=False)
    moving = []
    for ax, panel in zip(axes[0], panels, strict=True):
        _static(ax, panel, release_time_s, limits)
        _legend(ax, panel)
        moving.append(_Moving(ax, model, panel, release_time_s))
    writer = _writer(path)
    with atomic_path(path) as tmp, writer.saving(fig, str(tmp), dpi=DPI):
        fig.canvas.draw()
        background = fig.canvas.copy_from_bbox(fig.bbox)
        for i in range(len(panels[0].samples)):
            fig.canvas.restore_region(background)
            for m in moving:
                m.draw(i)
            writer.grab_frame()
    return path


def animate_hop(model: HopModel, columns: dict[str, np.ndarray], path: Path, *, title: str,
                release_time_s: float | None) -> Path:
    """Animate one hop (simulated or recorded) into `path` (.gif, or .mp4 with ffmpeg); return the path."""
    t = columns["t"]
    times = frame_times(t[0], t[-1], release_time_s)
    return _render(model, [_panel(model, "hop", columns, times)], path, title,
                   speed_label(times, release_time_s), release_time_s)


def animate_compare(model: HopModel, recording_columns: dict[str, np.ndarray],
                    model_columns: dict[str, np.ndarray], path: Path, *, title: str,
                    release_time_s: float | None) -> Path:
    """The recording and the refit model side by side, on one clock and one scale; return the path."""
    t0 = min(recording_columns["t"][0], model_columns["t"][0])
    t1 = max(recording_columns["t"][-1], model_columns["t"][-1])
    times = frame_times(t0, t1, release_time_s)
    panels = [_panel(model, "recording", recording_columns, times),
              _panel(model, "refit model", model_columns, times)]
    return _render(model, panels, path, title, speed_label(times, release_time_s), release_time_s)
