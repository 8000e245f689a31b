"""From a testbed's 3-D tracks to a recording: one clock, body CoMs, the arm's motion plane.

Readers (rosbag.py, mocap.py) hand over a `Tracks`: each vehicle's tracked
frame (a bag's localization pose, a rigid body of a motion-capture system) as
positions and quaternions on the source's clock, and where the source has them
the proximal joint's telemetry, its setpoints and the gripper command. `assemble`
turns that into recording columns (RECORDINGS.md):

- clocks: the recording runs over the time both vehicles are tracked, on AB1's
  pose samples; AB2 and the joint are interpolated to those times (quaternions
  by slerp), setpoints held from the last one sent; a gap in a source longer
  than GAP_FACTOR of its usual sample spacing stays a dropped (NaN) sample.
- body CoM: each tracked frame carries the problem's [tracking] offsets: the CoM
  is at `com_offset_m` and the body link's x axis along `link_x_axis` (PHYSICS.md).
- plane: the normal is AB1's proximal joint axis at the first sample; in-plane
  axes are the source's x axis (or y, if x is near the normal) made normal to it,
  and n x e1. What leaves that plane (CoM height change, tilt of each vehicle's
  joint axis) is measured and written into the header, never silently dropped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from hopplan.errors import InputError
from hopplan.io.recording import unwrap, write_recording
from hopplan.problem import Problem, VehicleTracking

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
        keep = np.concatenate([[True], np.diff(t[order]) > 0])  # a repeated stamp: keep the first
        object.__setattr__(self, "t", t[order][keep])
        object.__setattr__(self, "position", p[order][keep])
        object.__setattr__(self, "quat", q[order][keep])

    @property
    def valid(self) -> np.ndarray:
        return np.all(np.isfinite(self.position), axis=1) & np.all(np.isfinite(self.quat), axis=1) & (
            np.linalg.norm(np.nan_to_num(self.quat), axis=1) > 1e-9)

    def span(self) -> tuple[float, float]:
        t = self.t[self.valid]
        if t.size < 2:
            raise InputError(f"{self.label}: fewer than two tracked samples")
        return float(t[0]), float(t[-1])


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
    gripper: Series | None = None  # gripper goals sent; the first change in the recording is the release
    clock_origin_ns: int = 0  # what t = 0 of the tracks is on the source's own clock (Unix time for bags)
    extra_meta: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class Imported:
    """Recording columns (SI, radians, t from 0) and metadata, ready for recording.write_recording."""

    columns: dict[str, np.ndarray]
    meta: dict[str, str]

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


def _body(rot: Rotation, pos: np.ndarray, spec: VehicleTracking) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body CoM (M, 3), body link x axis (M, 3) and proximal joint axis (M, 3) in the source frame."""
    def unit(v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        return v / np.linalg.norm(v)

    return (pos + rot.apply(np.asarray(spec.com_offset_m, dtype=float)), rot.apply(unit(spec.link_x_axis)),
            rot.apply(unit(spec.proximal_axis)))


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _angle(explicit: float | None, measured: float, missing: str) -> float:
    if explicit is not None:
        return explicit
    if not math.isfinite(measured):
        raise InputError(missing)
    return measured


def assemble(problem: Problem, tracks: Tracks, *, start_angle_rad: float | None = None,
             release_angle_rad: float | None = None, release_time_s: float | None = None) -> Imported:
    """Recording columns and metadata from a reader's tracks (see the module docstring).

    `release_time_s` (on the output clock, t = 0 at the first sample) overrides the
    gripper command; the angles override what the joint's setpoints or telemetry say.
    """
    cfg = problem.tracking
    (a0, a1), (b0, b1) = tracks.ab1.span(), tracks.ab2.span()
    lo, hi = max(a0, b0), min(a1, b1)
    if hi <= lo:
        origin = tracks.clock_origin_ns * 1e-9
        raise InputError(f"the clocks do not overlap: {tracks.ab1.label} covers {origin + a0:.3f} to "
                         f"{origin + a1:.3f} s, {tracks.ab2.label} covers {origin + b0:.3f} to {origin + b1:.3f} s")
    times = tracks.ab1.t[(tracks.ab1.t >= lo) & (tracks.ab1.t <= hi)]
    if times.size < 2:
        raise InputError(f"{tracks.ab1.label} and {tracks.ab2.label} share fewer than two samples in time")

    poses = {}
    for name, track, spec in (("ab1", tracks.ab1, cfg.ab1), ("ab2", tracks.ab2, cfg.ab2)):
        pos, rot, good = resample_pose(track, times)
        if not good.any():
            raise InputError(f"{track.label}: not tracked at any of the times both vehicles share")
        poses[name] = (*_body(rot, pos, spec), good)
    first = int(np.flatnonzero(poses["ab1"][3])[0])
    basis = plane_basis(poses["ab1"][2][first])
    e1, e2, n = basis

    columns: dict[str, np.ndarray] = {"t": times - times[0]}
    meta: dict[str, str] = {}
    for name, (com, xaxis, axis, good) in poses.items():
        columns[f"{name}_x"], columns[f"{name}_y"] = com @ e1, com @ e2
        theta = np.arctan2(xaxis @ e2, xaxis @ e1)
        theta[~good] = np.nan
        columns[f"{name}_theta"] = unwrap(theta)
        height = com[good] @ n
        tilt = np.degrees(np.arccos(np.clip(axis[good] @ n, -1.0, 1.0)))
        meta[f"out_of_plane_{name}_m"] = _fmt(np.max(np.abs(height - height[0])))
        meta[f"tilt_{name}_deg"] = _fmt(np.max(tilt))
        meta[f"dropped_samples_{name}"] = str(int(np.count_nonzero(~good)))

    offset = math.radians(cfg.joint_offset_deg)
    if tracks.q4 is not None:
        columns["q4"] = cfg.joint_sign * resample_series(tracks.q4, times, hold=False) + offset
    if tracks.q4_cmd is not None:
        columns["q4_cmd"] = cfg.joint_sign * resample_series(tracks.q4_cmd, times, hold=True) + offset

    if release_time_s is None and tracks.gripper is not None and tracks.gripper.t.size:
        # The release: the first gripper goal in the recording that differs from the one in force
        # at its start (the grasp), so a grasp commanded before the recording is not taken for it.
        g = tracks.gripper
        held = resample_series(g, times[:1], hold=True)[0]
        held = g.value[0] if not math.isfinite(held) else held
        changed = np.flatnonzero((g.t > times[0]) & (np.abs(g.value - held) > 1e-9))
        if changed.size:
            release_time_s = float(g.t[changed[0]] - times[0])

    def joint_at(t_s: float | None) -> float:
        """q4 at a time of the output clock: the setpoint then in force, else the telemetry."""
        if t_s is None:
            return math.nan
        at = np.array([t_s + times[0]])
        for series, hold in ((tracks.q4_cmd, True), (tracks.q4, False)):
            if series is not None:
                value = float(resample_series(series, at, hold=hold)[0])
                if math.isfinite(value):
                    return cfg.joint_sign * value + offset
        return math.nan

    start = _angle(start_angle_rad, joint_at(0.0),
                   "start_angle_deg: the data have no q4 or q4 setpoint at the start; give --start-angle [deg]")
    release = _angle(release_angle_rad, joint_at(release_time_s),
                     "release_angle_deg: the data have no q4 or q4 setpoint at the release time; give "
                     "--release-angle [deg]" if release_time_s is not None else
                     "release_angle_deg: no release time in the data (no gripper command); give "
                     "--release-angle [deg] (and --release-time [s])")
    head = {
        "problem": problem.name,
        "start_angle_deg": _fmt(math.degrees(start)),
        "release_angle_deg": _fmt(math.degrees(release)),
    }
    if release_time_s is not None:
        head["release_time"] = f"{release_time_s:.6f}"
    head["source"] = tracks.source
    head["time_origin_s"] = f"{(tracks.clock_origin_ns + round(times[0] * 1e9)) * 1e-9:.6f}"
    head["plane_normal"] = " ".join(_fmt(x) for x in n)
    return Imported(columns, {**head, **meta, **tracks.extra_meta})
