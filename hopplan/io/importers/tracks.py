"""What a testbed reader hands over: tracked frames and joint signals on the source's clock,
resampled onto the recording's times; and the recording they become.

A `Tracks` holds each vehicle's tracked frame (a bag's localization pose, a rigid body of
a motion-capture system) as positions and quaternions, and where the source has them
the proximal joint's telemetry, its setpoints and the gripper's goals and state. A gap
longer than GAP_FACTOR usual sample spacings stays a dropped (NaN) sample when resampled.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hopplan.errors import InputError
from hopplan.io.recording import write_recording
from hopplan.problem import VehicleTracking

GAP_FACTOR = 3.0  # a gap longer than this many usual sample spacings is a dropout


@dataclass(frozen=True, eq=False)
class PoseTrack:
    """A tracked frame over time: t (N,) [s, source clock], position (N, 3) [m], quaternion (N, 4) x y z w.

    A row with any NaN is a dropped sample (an occluded rigid body). Samples are sorted on construction.
    """

    label: str
    t: np.ndarray
    position: np.ndarray
    quat: np.ndarray

    def __post_init__(self) -> None:
        t, p, q = (np.asarray(a, dtype=float) for a in (self.t, self.position, self.quat))
        if t.ndim != 1 or p.shape != (len(t), 3) or q.shape != (len(t), 4):
            raise ValueError(f"{self.label}: shapes t {t.shape}, position {p.shape}, quat {q.shape} do not match")
        order = np.argsort(t, kind="stable")
        keep = np.concatenate([[True], np.diff(t[order]) > 0]) if t.size else np.zeros(0, bool)
        object.__setattr__(self, "t", t[order][keep])
        object.__setattr__(self, "position", p[order][keep])
        object.__setattr__(self, "quat", q[order][keep])

    @property
    def valid(self) -> np.ndarray:
        """Per sample: tracked (finite position and a non-zero quaternion)."""
        return np.all(np.isfinite(self.position), axis=1) & np.all(np.isfinite(self.quat), axis=1) & (
            np.linalg.norm(np.nan_to_num(self.quat), axis=1) > 1e-9)

    def span(self) -> tuple[float, float]:
        """First and last tracked time [s]; an InputError if fewer than two samples are tracked."""
        t = self.t[self.valid]
        if t.size < 2:
            raise InputError(f"{self.label}: fewer than two tracked samples")
        return float(t[0]), float(t[-1])

    def shifted(self, dt: float) -> PoseTrack:
        """The same track with `dt` [s] added to its stamps (a clock offset taken out)."""
        return PoseTrack(self.label, self.t + dt, self.position, self.quat)


@dataclass(frozen=True, eq=False)
class Series:
    """A scalar signal on the source clock: t (N,) [s], value (N,) (a joint angle [rad], a gripper goal)."""

    label: str
    t: np.ndarray
    value: np.ndarray

    def __post_init__(self) -> None:
        t, v = np.asarray(self.t, dtype=float), np.asarray(self.value, dtype=float)
        order = np.argsort(t, kind="stable")
        keep = np.concatenate([[True], np.diff(t[order]) > 0]) if t.size else np.zeros(0, bool)
        object.__setattr__(self, "t", t[order][keep])
        object.__setattr__(self, "value", v[order][keep])


@dataclass(frozen=True, eq=False)
class Tracks:
    """What a reader found: both vehicles' tracked frames and AB1's joint signals where present."""

    ab1: PoseTrack
    ab2: PoseTrack
    source: str  # one line for the recording's `source:` key
    q4: Series | None = None  # proximal joint telemetry, in the source's joint convention
    q4_cmd: Series | None = None  # proximal joint setpoints sent, same convention
    gripper: Series | None = None  # gripper goals sent; the first that opens it is the release
    gripper_state: Series | None = None  # the gripper's telemetry; its opening is the release without goals
    clock_origin_ns: int = 0  # what t = 0 of the tracks is on the source's own clock (Unix time for bags)
    own_clocks: bool = False  # AB2 was stamped by its own clock: estimate the offset
    frames: tuple[VehicleTracking, VehicleTracking] | None = None  # the tracked frames when [tracking] is silent
    frames_label: str = ""  # what those frames are, for the header
    up_axis: str | None = None  # the source frame's usual up axis ('y', 'z') when the motion cannot tell
    notes: tuple[str, ...] = ()  # what the reader decided (bags swapped, merged): shown in the summary
    extra_meta: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Imported:
    """Recording columns (SI, radians, t from 0) and metadata, ready for recording.write_recording."""

    columns: dict[str, np.ndarray]
    meta: dict[str, str]
    summary: tuple[str, ...] = ()  # what a user checks before trusting the recording

    def write(self, path: str | Path) -> None:
        """Write the recording whole (recording.write_recording); an unwritable path is an InputError."""
        try:
            write_recording(path, self.columns, self.meta)
        except OSError as exc:
            raise InputError(f"{path}: cannot write the recording: {exc.strerror or exc}") from None


def _covered(src_t: np.ndarray, valid: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Where a source sampled at `src_t` (`valid`: not dropped) says something at `times`.

    A time on a source sample takes that sample's validity; between two samples it
    needs both valid and no further apart than GAP_FACTOR usual steps; outside, nothing.
    """
    n = src_t.size
    if n < 2:
        return np.zeros(times.shape, bool)
    i = np.searchsorted(src_t, times)
    hi = np.clip(i, 1, n - 1)
    exact = (i < n) & (src_t[np.clip(i, 0, n - 1)] == times)
    gap_ok = src_t[hi] - src_t[hi - 1] <= GAP_FACTOR * float(np.median(np.diff(src_t))) + 1e-12
    between = (i >= 1) & (i <= n - 1) & valid[hi - 1] & valid[hi] & gap_ok
    return np.where(exact, valid[np.clip(i, 0, n - 1)], between)


def resample_pose(track: PoseTrack, times: np.ndarray) -> tuple[np.ndarray, Rotation, np.ndarray]:
    """Position (M, 3), rotation (M) and a validity mask at `times`: linear and slerp, NaN across gaps."""
    ok = track.valid
    t, p, q = track.t[ok], track.position[ok], track.quat[ok]
    if t.size < 2:
        raise InputError(f"{track.label}: fewer than two tracked samples")
    good = _covered(track.t, ok, times)
    pos = np.column_stack([np.interp(times, t, p[:, k]) for k in range(3)])
    rot = Slerp(t, Rotation.from_quat(q))(np.clip(times, t[0], t[-1]))
    pos[~good] = np.nan
    return pos, rot, good


def resample_series(series: Series, times: np.ndarray, *, hold: bool) -> np.ndarray:
    """A scalar at `times`: linear between samples, or `hold` the last value sent (setpoints); NaN outside."""
    ok = np.isfinite(series.value)
    t, v = series.t[ok], series.value[ok]
    if t.size == 0:
        return np.full(times.shape, np.nan)
    if hold:
        i = np.searchsorted(t, times, side="right") - 1
        return np.where(i >= 0, v[np.clip(i, 0, None)], np.nan)
    out = np.interp(times, t, v)
    out[~_covered(series.t, ok, times)] = np.nan
    return out


def plane_basis(normal: np.ndarray) -> np.ndarray:
    """Rows e1, e2, n: in-plane axes and the unit normal (e1 from the source's x axis, or y)."""
    n = normal / np.linalg.norm(normal)
    for axis in np.eye(3)[:2]:
        e1 = axis - (axis @ n) * n
        if np.linalg.norm(e1) > 0.3:
            e1 /= np.linalg.norm(e1)
            return np.vstack([e1, np.cross(n, e1), n])
    raise AssertionError("unreachable: x and y cannot both be near a unit normal")


def unit(v: Sequence[float] | np.ndarray) -> np.ndarray:
    """`v` scaled to length 1."""
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def body_axes(rot: Rotation, pos: np.ndarray, spec: VehicleTracking) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body CoM (M, 3), body link x axis (M, 3) and proximal joint axis (M, 3) in the source frame."""
    return (pos + rot.apply(np.asarray(spec.com_offset_m, dtype=float)), rot.apply(unit(spec.link_x_axis)),
            rot.apply(unit(spec.proximal_axis)))


def fmt(x: float) -> str:
    """A number for the recording's header."""
    return f"{x:.6g}"
