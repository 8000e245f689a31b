"""From a testbed's 3-D tracks to a recording: one clock, body CoMs, the arm's motion plane.

Readers (rosbag.py, mocap.py) hand over a `Tracks`: each vehicle's tracked
frame (a bag's localization pose, a rigid body of a motion-capture system) as
positions and quaternions on the source's clock, and where the source has them
the proximal joint's telemetry, its setpoints and the gripper's goals and state.
`assemble` turns that into recording columns (docs/recordings.md):

- body CoM: each tracked frame carries the problem's [tracking] offsets (else the
  reader's defaults, e.g. an Astrobee's body frame, else the axes found from the
  motion, see `detect_up`): the CoM at `com_offset_m`, the body link's x axis
  along `link_x_axis`, the joint axis along `proximal_axis` (docs/physics.md).
- plane: the normal is AB1's proximal joint axis at the first sample; in-plane
  axes are the source's x axis (or y, if x is near the normal) made normal to it,
  and n x e1. What leaves that plane (CoM height change, tilt of each vehicle's
  joint axis) is measured and written into the header, never silently dropped.
- clocks: two robots stamp with two clocks; their offset is estimated from the
  rigid stack before the release (AB2's heading - AB1's heading - q4 is constant
  while both grip the handrail, `clock_offset`) and taken out. The recording runs
  over the time both vehicles and the joint telemetry are present, on AB1's pose
  samples; AB2 and the joint are interpolated to those times (quaternions by slerp),
  setpoints held from the last one sent and, before the first, at the rest value;
  a gap longer than GAP_FACTOR usual sample spacings stays a dropped (NaN) sample.
- release: the first gripper goal that opens it (a goal sent once counts), else the
  gripper's own opening in its telemetry.
- checks: what cannot be a hop on a table (a joint axis far from the plane, the
  bodies too far apart to grip one handrail, q4 far outside its limits, a stream
  too sparse) is refused; the rest is summed up in `Imported.summary`.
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
MIN_RATE_HZ = 5.0  # a pose stream sparser than this cannot follow a toss
MAX_TILT_DEG = 20.0  # a joint axis further than this from the plane normal: wrong axes, not a table
MAX_OUT_OF_PLANE_M = 0.05  # a body rising or sinking more than this is not on an air bearing
LIMIT_SLACK_DEG = 5.0  # q4 this far beyond its limits: a wrong sign or offset in [tracking]
MAX_CLOCK_OFFSET_S = 2.0  # the two robots' clock offsets searched
MAX_RIGID_CHI2 = 9.0  # a rigid-stack fit worse than this (reduced chi-square): no clock offset from it
UP_MIN_TURN_DEG = 5.0  # samples turned at least this much from the first tell the turning axis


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
        return np.all(np.isfinite(self.position), axis=1) & np.all(np.isfinite(self.quat), axis=1) & (
            np.linalg.norm(np.nan_to_num(self.quat), axis=1) > 1e-9)

    def span(self) -> tuple[float, float]:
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


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _body(rot: Rotation, pos: np.ndarray, spec: VehicleTracking) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body CoM (M, 3), body link x axis (M, 3) and proximal joint axis (M, 3) in the source frame."""
    return (pos + rot.apply(np.asarray(spec.com_offset_m, dtype=float)), rot.apply(_unit(spec.link_x_axis)),
            rot.apply(_unit(spec.proximal_axis)))


def _fmt(x: float) -> str:
    return f"{x:.6g}"


def _rate_hz(t: np.ndarray) -> float:
    return 1.0 / float(np.median(np.diff(t))) if t.size > 1 else math.nan


# ------------------------------------------------------------------------------------ the up axis


def turning_axis(tracks: list[PoseTrack]) -> tuple[np.ndarray | None, float]:
    """The source-frame axis the bodies turn about (unit), from every sample turned at least
    UP_MIN_TURN_DEG from its track's first; None if no body turns that much. Also the spread of
    those samples' axes about it [deg]: a few tenths for bodies on a table, tens for the wrong
    reading of a rotation."""
    axes = []
    for track in tracks:
        ok = track.valid
        if ok.sum() < 2:
            continue
        rot = Rotation.from_quat(track.quat[ok])
        rel = (rot * rot[0].inv()).as_rotvec()
        big = np.linalg.norm(rel, axis=1) > math.radians(UP_MIN_TURN_DEG)
        axes.append(rel[big] / np.linalg.norm(rel[big], axis=1)[:, None])
    if not axes or not sum(len(a) for a in axes):
        return None, math.nan
    a = np.vstack(axes)
    a *= np.where(a @ a[0] < 0, -1.0, 1.0)[:, None]  # one sign: turning either way is about one axis
    mean = _unit(a.mean(axis=0))
    return mean, float(np.degrees(np.max(np.arccos(np.clip(a @ mean, -1.0, 1.0)))))


def _detected_frame(track: PoseTrack, up: np.ndarray) -> tuple[VehicleTracking, str]:
    """A tracked frame's axes from the table's up direction: its joint axis is up (the body axis
    nearest to it where within 10 deg, as for a rigid body defined level), its link x axis its
    first axis across that; no CoM offset."""
    rot = Rotation.from_quat(track.quat[track.valid][0])
    local = rot.inv().apply(up)
    k = int(np.argmax(np.abs(local)))
    if abs(local[k]) > math.cos(math.radians(10.0)):
        local = np.sign(local[k]) * np.eye(3)[k]
        said = f"body {'-' if local[k] < 0 else '+'}{'XYZ'[k]}"
    else:
        said = "(" + ", ".join(f"{x:.3f}" for x in local) + ")"
    x = next(e for e in np.eye(3) if abs(e @ local) < 0.9)
    x = x - (x @ local) * local
    return VehicleTracking(link_x_axis=tuple(_unit(x)), proximal_axis=tuple(local)), said


def _up(turning: np.ndarray | None, convention: str | None) -> tuple[np.ndarray | None, str]:
    """The table's up direction: the axis the bodies turn about, pointing up as the export's frame
    has it (`convention`: 'y' for Y-up, 'z' for Z-up) where that axis is near it, else along the
    positive source axis nearest to it; without a turn, the convention's axis."""
    if turning is None:
        if convention is None:
            return None, ""
        return np.eye(3)["xyz".index(convention)], f"the export's {convention.upper()}-up frame (no body turns)"
    ref = np.eye(3)["xyz".index(convention)] if convention else None
    if ref is not None and abs(turning @ ref) >= 0.5:
        how = f"the axis the bodies turn about (the export's {convention.upper()}-up frame)"
    else:
        k = int(np.argmax(np.abs(turning)))
        ref = np.eye(3)[k]
        how = f"the axis the bodies turn about, up along +{'XYZ'[k]}"
    return (turning if turning @ ref >= 0 else -turning), how


def _frames(problem: Problem, tracks: Tracks) -> tuple[VehicleTracking, VehicleTracking, np.ndarray | None,
                                                       dict[str, str]]:
    """The tracked frames to use (the [tracking] table, else the reader's, else found from the
    motion) and the table's up direction from the motion (None where the bodies barely turn)."""
    cfg = problem.tracking
    up, spread = turning_axis([tracks.ab1, tracks.ab2])
    meta: dict[str, str] = {}
    if up is not None:
        meta["turning_axis"] = " ".join(_fmt(x) for x in up) + f" (spread {spread:.2g} deg)"
    out = []
    for name, given, track, default in (("ab1", cfg.ab1, tracks.ab1, tracks.frames and tracks.frames[0]),
                                        ("ab2", cfg.ab2, tracks.ab2, tracks.frames and tracks.frames[1])):
        if given is not None:
            out.append(given)
            meta[f"tracking_{name}"] = f"[tracking.{name}] of {problem.label}"
        elif default:
            out.append(default)
            meta[f"tracking_{name}"] = tracks.frames_label
        else:
            axis, how = _up(up, tracks.up_axis)
            if axis is None:
                raise InputError(f"{track.label}: the bodies barely turn, so their up axis is unknown: give "
                                 f"[tracking.{name}] proximal_axis in {problem.label}")
            spec, said = _detected_frame(track, axis)
            out.append(spec)
            meta[f"tracking_{name}"] = f"joint axis {said} from {how}, link x axis {spec.link_x_axis}"
    return out[0], out[1], up, meta


# ------------------------------------------------------------------------------------ the clocks


def _planar(track: PoseTrack, spec: VehicleTracking, basis: np.ndarray) -> np.ndarray:
    """A body's planar CoM and heading (unwrapped) on its own valid samples: rows t, x, y, theta."""
    ok = track.valid
    rot = Rotation.from_quat(track.quat[ok])
    com, xaxis, _ = _body(rot, track.position[ok], spec)
    return np.vstack([track.t[ok], com @ basis[0], com @ basis[1],
                      np.unwrap(np.arctan2(xaxis @ basis[1], xaxis @ basis[0]))])


def _noise(x: np.ndarray) -> float:
    """A signal's noise from its second differences (robust)."""
    d2 = np.diff(x, 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0)) if d2.size else 0.0


@dataclass(frozen=True)
class ClockOffset:
    """AB2's clock minus AB1's [s], its standard error [s] and the rigid-stack fit's reduced chi-square."""

    offset_s: float
    se_s: float
    chi2: float


def clock_offset(p1: np.ndarray, p2: np.ndarray, tq: np.ndarray, q4: np.ndarray, t_end: float) -> ClockOffset | None:
    """AB2's clock offset from the rigid stack: while both grip the handrail, L2, L3 and L4 turn
    together about the joint by q4, so in AB1's body frame AB2's CoM is J + R(q4) v and its heading
    AB1's + q4 + c, for constants J, v, c. AB2's stamps (`p2`, rows t x y theta as `_planar`) are
    shifted until they fit that best; AB1's (`p1`) and q4 share one clock.

    Uses the samples from up to 2 s before the joint first moves to `t_end` (the release): the rest
    pins the constants, the toss the shift. None where the joint does not move there."""
    moved = np.flatnonzero(np.abs(q4 - q4[0]) > max(5.0 * _noise(q4), math.radians(0.5)))
    if moved.size == 0 or tq[moved[0]] >= t_end:
        return None
    t1 = p1[0]
    w = (t1 >= tq[moved[0]] - 2.0) & (t1 <= t_end)
    if np.count_nonzero(w) < 10:
        return None
    tw, x1, y1, th1 = p1[:, w]
    q = np.interp(tw, tq, q4)
    c, s = np.cos(q), np.sin(q)
    one, zero = np.ones_like(q), np.zeros_like(q)
    c1, s1 = np.cos(th1), np.sin(th1)

    # AB2 smoothed before it is shifted: interpolating raw samples halves their noise's variance midway
    # between two, which would draw the offset to half a sample.
    from scipy.interpolate import make_smoothing_spline

    smooth = [make_smoothing_spline(p2[0], p2[k]) for k in (1, 2, 3)]

    def residuals(d: float, m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """The fit's residuals (positions in AB1's frame, then the turn) on the samples `m` (default:
        those AB2 covers at this shift), and `m`."""
        at = tw + d
        if m is None:
            m = (at >= p2[0, 0]) & (at <= p2[0, -1])
            if m.sum() < 0.8 * m.size:
                return None
        x2, y2, th2 = (sp(at[m]) for sp in smooth)
        dx, dy = x2 - x1[m], y2 - y1[m]
        rel = np.concatenate([c1[m] * dx + s1[m] * dy, -s1[m] * dx + c1[m] * dy])  # AB2's CoM in AB1's frame
        design = np.vstack([np.column_stack([one[m], zero[m], c[m], -s[m]]),
                            np.column_stack([zero[m], one[m], s[m], c[m]])])
        coef, *_ = np.linalg.lstsq(design, rel, rcond=None)
        turn = th2 - th1[m] - q[m]
        return np.concatenate([rel - design @ coef, turn - turn.mean()]), m

    scale = np.ones(3)  # each channel's noise, from the residuals at the best coarse offset

    def cost(d: float, m: np.ndarray | None = None) -> float:
        """The noise-weighted sum of squares per sample used, times all samples (comparable across d)."""
        got = residuals(d, m)
        if got is None:
            return math.inf
        r, m = got
        k = int(m.sum())
        return float(sum(np.sum((r[j * k:(j + 1) * k] / scale[j]) ** 2) for j in range(3)) / k * m.size)

    coarse = np.arange(-MAX_CLOCK_OFFSET_S, MAX_CLOCK_OFFSET_S + 1e-9, 0.005)
    for _ in range(2):  # weights from the best coarse offset's residuals, then the search again
        costs = np.array([cost(d) for d in coarse])
        if not np.isfinite(costs).any():
            return None
        r, m = residuals(float(coarse[int(np.argmin(costs))]))
        k = int(m.sum())
        scale = np.array([max(_noise(r[j * k:(j + 1) * k]), 1e-12) for j in range(3)])
    # Near it, on the samples AB2 covers at every shift tried (so the cost is smooth in d): a parabola.
    centre = float(coarse[int(np.argmin(costs))])
    fine = centre + np.arange(-0.02, 0.02 + 1e-9, 0.0005)
    fixed = (tw + fine[0] >= p2[0, 0]) & (tw + fine[-1] <= p2[0, -1])
    if fixed.sum() < 10:
        return None
    f = np.array([cost(d, fixed) for d in fine])
    near = np.abs(fine - fine[int(np.argmin(f))]) <= 0.006
    a2, a1, _ = np.polyfit(fine[near] - centre, f[near], 2)
    if a2 <= 0:
        return None
    best = centre - a1 / (2.0 * a2)
    chi2 = cost(best, fixed) / (3 * tw.size - 5)
    # cost(d) ~ cost(best) + a2 (d - best)^2: one standard error where it has risen by one, widened
    # by the fit's reduced chi-square where that is above one.
    se = math.sqrt(max(chi2, 1.0) / a2)
    return ClockOffset(float(best), se, chi2)


# ------------------------------------------------------------------------------------ the release


def _release_from_goals(g: Series, t0: float) -> tuple[float, str] | None:
    """The first gripper goal after t0 that opens it: above the goal in force before it, or, where
    none was sent before, any goal (an arm behaviour sends the open goal once)."""
    for k in np.flatnonzero(g.t > t0):
        if k == 0 or g.value[k] > g.value[k - 1] + 1e-9:
            return float(g.t[k]), "the gripper's open goal" if k == 0 else "the first gripper goal that opens it"
    return None


def _release_from_state(g: Series, t0: float) -> tuple[float, str] | None:
    """Where the gripper's telemetry starts to open (it is late by the gripper's reaction)."""
    ok = np.isfinite(g.value) & (g.t >= t0)
    t, v = g.t[ok], g.value[ok]
    if t.size < 3:
        return None
    span = float(np.max(v) - np.min(v))
    if span <= 0 or v[-1] - v[0] < 0.5 * span:
        return None
    k = int(np.argmax(v - v[0] > 0.1 * span))  # clearly opening ...
    start = np.flatnonzero(v[:k + 1] - v[0] <= 0.01 * span)  # ... from its last still sample
    return float(t[start[-1]]), "the gripper's telemetry starts to open (late by its reaction)"


# ------------------------------------------------------------------------------------ assembly


def _angle(explicit: float | None, measured: float, missing: str) -> float:
    if explicit is not None:
        return explicit
    if not math.isfinite(measured):
        raise InputError(missing)
    return measured


def _reach_m(problem: Problem) -> float:
    """The most the two body CoMs can be apart while gripping one handrail (arms straight)."""
    L = problem.links
    return (L.L1.length_m / 2 + math.hypot(*L.L1.joint_offset_m) + L.L2.length_m + L.L3.length_m
            + L.L4.length_m / 2 + math.hypot(*L.L4.joint_offset_m))


def assemble(problem: Problem, tracks: Tracks, *, start_angle_rad: float | None = None,
             release_angle_rad: float | None = None, release_time_s: float | None = None) -> Imported:
    """Recording columns, metadata and summary from a reader's tracks (see the module docstring).

    `release_time_s` (on the output clock, t = 0 at the first sample) overrides the
    gripper command; the angles override what the joint's setpoints or telemetry say.
    """
    cfg = problem.tracking
    spec1, spec2, up, meta = _frames(problem, tracks)
    notes = list(tracks.notes)
    origin = tracks.clock_origin_ns * 1e-9
    sign, offset = cfg.joint_sign, math.radians(cfg.joint_offset_deg)

    def joint(series: Series | None) -> Series | None:
        return None if series is None else Series(series.label, series.t, sign * series.value + offset)

    q4s, cmds = joint(tracks.q4), joint(tracks.q4_cmd)
    if q4s is not None and not np.isfinite(q4s.value).any():
        q4s = None
    ab1, ab2 = tracks.ab1, tracks.ab2
    first1 = Rotation.from_quat(ab1.quat[ab1.valid][0]) if ab1.valid.any() else None
    if first1 is None:
        raise InputError(f"{ab1.label}: no tracked samples")
    basis = plane_basis(first1.apply(_unit(spec1.proximal_axis)))
    e1, e2, n = basis

    if tracks.own_clocks:
        release_s = _release_on_source(tracks, ab1.t[ab1.valid][0], release_time_s)
        found = None
        if q4s is not None and ab2.valid.sum() > 2 and release_s is not None:
            ok = np.isfinite(q4s.value)
            found = clock_offset(_planar(ab1, spec1, basis), _planar(ab2, spec2, basis), q4s.t[ok],
                                 q4s.value[ok], release_s)
        if found is None:
            meta["clock_offset_ab2_s"] = "not estimated (needs AB1's joint telemetry moving before a known release)"
            notes.append("AB2's clock offset: not estimated (needs q4 telemetry and a release); clocks taken as "
                         "they are")
        elif found.chi2 > MAX_RIGID_CHI2:
            meta["clock_offset_ab2_s"] = (f"not applied: the stack does not turn rigidly about the joint before the "
                                          f"release at any offset (reduced chi-square {found.chi2:.3g})")
            notes.append(f"AB2's clock offset: not applied (the stack is not rigid before the release: reduced "
                         f"chi-square {found.chi2:.3g} at the best offset {found.offset_s * 1e3:+.1f} ms)")
        else:
            ab2 = ab2.shifted(-found.offset_s)
            meta["clock_offset_ab2_s"] = f"{found.offset_s:.6f} +- {found.se_s:.6f} (taken out of AB2's stamps)"
            notes.append(f"AB2's clock is {found.offset_s * 1e3:+.1f} +- {found.se_s * 1e3:.1f} ms off AB1's (from "
                         "the rigid stack before the release): taken out")

    (a0, a1), (b0, b1) = ab1.span(), ab2.span()
    lo, hi = max(a0, b0), min(a1, b1)
    if hi <= lo:
        raise InputError(f"the clocks do not overlap: {ab1.label} covers {origin + a0:.3f} to "
                         f"{origin + a1:.3f} s, {ab2.label} covers {origin + b0:.3f} to {origin + b1:.3f} s")
    if q4s is not None:  # the recording starts where the joint telemetry does, so its start angle is known
        first_q = float(q4s.t[np.isfinite(q4s.value)][0])
        if first_q > lo:
            if first_q >= hi:
                raise InputError(f"{q4s.label}: starts at {origin + first_q:.3f} s, after both vehicles' tracks "
                                 "end")
            notes.append(f"starts {(first_q - lo) * 1e3:.0f} ms after the poses, where the joint telemetry does")
            lo = first_q
    times = ab1.t[(ab1.t >= lo) & (ab1.t <= hi)]
    if times.size < 2:
        raise InputError(f"{ab1.label} and {ab2.label} share fewer than two samples in time")

    columns: dict[str, np.ndarray] = {"t": times - times[0]}
    geometry = {}
    for name, track, spec in (("ab1", ab1, spec1), ("ab2", ab2, spec2)):
        pos, rot, good = resample_pose(track, times)
        if not good.any():
            raise InputError(f"{track.label}: not tracked at any of the times both vehicles share")
        com, xaxis, axis = _body(rot, pos, spec)
        columns[f"{name}_x"], columns[f"{name}_y"] = com @ e1, com @ e2
        theta = np.arctan2(xaxis @ e2, xaxis @ e1)
        theta[~good] = np.nan
        columns[f"{name}_theta"] = unwrap(theta)
        height = com[good] @ n
        tilt = np.degrees(np.arccos(np.clip(np.abs(axis[good] @ n), 0.0, 1.0)))  # either way up
        geometry[name] = (float(np.max(np.abs(height - height[0]))), float(np.max(tilt)), com[good][0])
        meta[f"out_of_plane_{name}_m"] = _fmt(geometry[name][0])
        meta[f"tilt_{name}_deg"] = _fmt(geometry[name][1])
        meta[f"dropped_samples_{name}"] = str(int(np.count_nonzero(~good)))
        rate = _rate_hz(track.t[track.valid & (track.t >= lo) & (track.t <= hi)])
        if rate < MIN_RATE_HZ:
            raise InputError(f"{track.label}: {rate:.3g} Hz: too sparse to follow a toss (at least "
                             f"{MIN_RATE_HZ:g} Hz)")
    _check_geometry(problem, geometry, up, n, spec1)

    if q4s is not None:
        columns["q4"] = resample_series(q4s, times, hold=False)
    cmd_note, rest_cmd = None, None
    if cmds is not None:
        columns["q4_cmd"], rest_cmd, cmd_note = _held_command(cmds, q4s, times, problem)

    release_how = "--release-time"
    if release_time_s is None:
        found_rel = _release_on_source(tracks, times[0], None)
        if found_rel is not None:
            release_time_s = found_rel - times[0]
            release_how = _release_source(tracks, times[0])
    if release_time_s is not None and not 0.0 < release_time_s < columns["t"][-1]:
        raise InputError(f"release_time {release_time_s:g} s ({release_how}) is not inside the recording "
                         f"(0 to {columns['t'][-1]:g} s)")

    def joint_at(t_s: float | None) -> float:
        """q4 at a time of the output clock: the setpoint then in force (the rest value before the
        first), else the telemetry."""
        if t_s is None:
            return math.nan
        at = np.array([t_s + times[0]])
        if cmds is not None:
            value = float(resample_series(cmds, at, hold=True)[0])
            if math.isfinite(value) or rest_cmd is not None:
                return value if math.isfinite(value) else rest_cmd
        return float(resample_series(q4s, at, hold=False)[0]) if q4s is not None else math.nan

    start = _angle(start_angle_rad, joint_at(0.0),
                   "start_angle_deg: the data have no q4 or q4 setpoint at the start; give --start-angle [deg]")
    release = _angle(release_angle_rad, joint_at(release_time_s),
                     "release_angle_deg: the data have no q4 or q4 setpoint at the release time; give "
                     "--release-angle [deg]" if release_time_s is not None else
                     "release_angle_deg: no release time in the data (no gripper command); give "
                     "--release-angle [deg] (and --release-time [s])")
    _check_joint(problem, columns, start, release)
    pose_note = None
    if "q4" not in columns and "q4_cmd" not in columns and release_time_s is not None:
        columns["q4_pose"], pose_note = _q4_from_poses(columns, start, release_time_s)
    head = {
        "problem": problem.name,
        "start_angle_deg": _fmt(math.degrees(start)),
        "release_angle_deg": _fmt(math.degrees(release)),
    }
    if release_time_s is not None:
        head["release_time"] = f"{release_time_s:.6f}"
        head["release_source"] = release_how
    head["source"] = tracks.source
    head["time_origin_s"] = f"{(tracks.clock_origin_ns + round(times[0] * 1e9)) * 1e-9:.6f}"
    head["plane_normal"] = " ".join(_fmt(x) for x in n)
    if cmd_note:
        head["q4_cmd_rest"] = cmd_note
    if pose_note:
        head["q4_pose"] = pose_note
    meta = {**head, **meta, **tracks.extra_meta}
    summary = _summary(columns, meta, tracks, ab1, ab2, q4s, cmds, problem, notes, (lo, hi))
    return Imported(columns, meta, tuple(summary))


def _release_on_source(tracks: Tracks, t0: float, release_time_s: float | None) -> float | None:
    """The release on the source clock: given (from t0), else the gripper goals', else its telemetry's."""
    if release_time_s is not None:
        return t0 + release_time_s
    for series, find in ((tracks.gripper, _release_from_goals), (tracks.gripper_state, _release_from_state)):
        if series is not None and series.t.size:
            found = find(series, t0)
            if found is not None:
                return found[0]
    return None


def _release_source(tracks: Tracks, t0: float) -> str:
    for series, find in ((tracks.gripper, _release_from_goals), (tracks.gripper_state, _release_from_state)):
        if series is not None and series.t.size and (found := find(series, t0)) is not None:
            return f"{found[1]} ({series.label})"
    raise AssertionError("unreachable: called only where a release was found")


def _q4_from_poses(columns: dict[str, np.ndarray], start: float, release_s: float) -> tuple[np.ndarray, str]:
    """AB1's q4 from the bodies' headings where no joint is recorded: while both grip the handrail,
    AB2's heading - AB1's = q4 + q5 + q6 with q5 + q6 held, so q4 is the start angle plus that
    difference's change since the rest (the samples before it first leaves its start by 5 noise
    levels, at least 0.5 deg). Up to the release only: past it the difference says nothing of q4."""
    t = columns["t"]
    rel = columns["ab2_theta"] - columns["ab1_theta"]
    ok = np.isfinite(rel)
    moved = np.abs(rel - np.nanmedian(rel[ok][:10])) > max(5.0 * _noise(rel[ok]), math.radians(0.5))
    rest = ok & (np.cumsum(moved) == 0)
    if rest.sum() < 3:
        rest = ok & (np.arange(t.size) < 10)
    q = start + rel - float(np.mean(rel[rest]))
    q[t > release_s] = np.nan
    return q, (f"not measured: AB1's q4 from the bodies' headings, the start angle plus the change of ab2_theta - "
               f"ab1_theta since the rest (t < {t[rest][-1]:.3f} s), q5 and q6 held; up to the release only")


def _held_command(cmds: Series, q4s: Series | None, times: np.ndarray,
                  problem: Problem) -> tuple[np.ndarray, float | None, str | None]:
    """q4_cmd at `times`: each setpoint held until the next; before the first one sent, the rest value
    (the first setpoint where it starts from where the joint rests, else the joint at rest)."""
    cmd = resample_series(cmds, times, hold=True)
    before = ~np.isfinite(cmd)
    if not before.any() or not np.isfinite(cmd).any():
        return cmd, None, None
    first_t, first_v = float(cmds.t[np.isfinite(cmds.value)][0]), float(cmd[np.isfinite(cmd)][0])
    rest, how = first_v, "the first setpoint"
    if q4s is not None:
        still = q4s.value[(q4s.t < first_t) & np.isfinite(q4s.value)]
        if still.size:
            at_rest = float(np.median(still))
            step = math.radians(problem.servo.encoder_resolution_deg)
            if abs(at_rest - first_v) > max(3.0 * step, math.radians(0.5)):
                rest, how = at_rest, "the joint at rest (the first setpoint is away from it)"
    cmd[before] = rest
    return cmd, rest, (f"before the first setpoint ({times[before][-1] - times[0]:.3f} s and earlier): held at "
                 f"{math.degrees(rest):.6g} deg, {how}")


def _check_geometry(problem: Problem, geometry: dict, up: np.ndarray | None, n: np.ndarray,
                    spec1: VehicleTracking) -> None:
    """Refuse what cannot be two vehicles gripping one handrail on a table."""
    if up is not None:
        off = math.degrees(math.acos(min(1.0, abs(float(up @ n)))))
        if off > MAX_TILT_DEG:
            raise InputError(f"AB1's joint axis is {off:.0f} deg from the axis the bodies turn about: the plane "
                             f"comes out wrong (tracking.ab1.proximal_axis of {problem.label}, or the export's "
                             "up axis)")
    for name, (height, tilt, _) in geometry.items():
        key = f"tracking.{name}.proximal_axis"
        if tilt > MAX_TILT_DEG:
            raise InputError(f"{name.upper()}'s joint axis is {tilt:.0f} deg from the plane of AB1's joint: the "
                             f"tracked frame's axes are not the vehicle's ({key} of {problem.label}, or the "
                             "export's up axis), or it is not on the table")
        if height > MAX_OUT_OF_PLANE_M:
            raise InputError(f"{name.upper()} moves {height:.3g} m out of the plane of AB1's joint (at most "
                             f"{MAX_OUT_OF_PLANE_M:g} m on a table): wrong tracked axes ({key}) or not on the table")
    apart = float(np.linalg.norm(geometry["ab1"][2] - geometry["ab2"][2]))
    reach = _reach_m(problem)
    if apart > 1.2 * reach + 0.05:
        raise InputError(f"the two bodies are {apart:.3g} m apart at the start, but gripping one handrail they "
                         f"are at most {reach:.3g} m apart ({problem.label}): wrong rigid bodies, namespaces or "
                         "bags?")


def _check_joint(problem: Problem, columns: dict[str, np.ndarray], start: float, release: float) -> None:
    q4 = problem.joints.q4
    lo, hi = q4.lower - math.radians(LIMIT_SLACK_DEG), q4.upper + math.radians(LIMIT_SLACK_DEG)
    for col in ("q4", "q4_cmd"):
        if col in columns and np.isfinite(columns[col]).any():
            a, b = float(np.nanmin(columns[col])), float(np.nanmax(columns[col]))
            if a < lo or b > hi:
                raise InputError(f"{col} spans {math.degrees(a):.1f} to {math.degrees(b):.1f} deg, outside the q4 "
                                 f"joint limits [{q4.lower_deg:g}, {q4.upper_deg:g}] deg of {problem.label}: "
                                 "tracking.joint_sign or joint_offset_deg is wrong, or the joint is another")
    for what, value in (("start", start), ("release", release)):
        if not lo <= value <= hi:
            raise InputError(f"{what} angle {math.degrees(value):.1f} deg is outside the q4 joint limits "
                             f"[{q4.lower_deg:g}, {q4.upper_deg:g}] deg of {problem.label}")


def _summary(columns: dict[str, np.ndarray], meta: dict[str, str], tracks: Tracks, ab1: PoseTrack,
             ab2: PoseTrack, q4s: Series | None, cmds: Series | None, problem: Problem, notes: list[str],
             window: tuple[float, float]) -> list[str]:
    """Lines a user checks: rates, duration, plane, release, joint range, what was decided."""
    lo, hi = window
    t = columns["t"]

    def rate(label: str, ts: np.ndarray) -> str:
        inside = ts[(ts >= lo - 1e-9) & (ts <= hi + 1e-9)]
        return f"{label} {_rate_hz(inside):.4g} Hz" if inside.size > 1 else f"{label} (no samples)"

    streams = [rate(f"AB1 {ab1.label.split(' in ')[0].removeprefix('AB1 ')}", ab1.t[ab1.valid]),
               rate(f"AB2 {ab2.label.split(' in ')[0].removeprefix('AB2 ')}", ab2.t[ab2.valid])]
    for name, s in (("q4", q4s), ("q4_cmd", cmds)):
        if s is not None:
            streams.append(rate(name, s.t))
    lines = [f"{t.size} samples over {t[-1]:.3f} s; streams: {', '.join(streams)}"]
    lines.append(f"plane: tilt AB1 {float(meta['tilt_ab1_deg']):.2f} deg, AB2 {float(meta['tilt_ab2_deg']):.2f} "
                 f"deg; out of plane AB1 {float(meta['out_of_plane_ab1_m']) * 1e3:.1f} mm, AB2 "
                 f"{float(meta['out_of_plane_ab2_m']) * 1e3:.1f} mm")
    if "release_time" in meta:
        lines.append(f"release at {meta['release_time']} s ({meta['release_source']}); start angle "
                     f"{meta['start_angle_deg']} deg, release angle {meta['release_angle_deg']} deg")
    else:
        lines.append(f"release: unknown; start angle {meta['start_angle_deg']} deg, release angle "
                     f"{meta['release_angle_deg']} deg")
    joint = [c for c in ("q4", "q4_cmd", "q4_pose") if c in columns]
    if joint:
        spans = ", ".join(f"{c} {math.degrees(np.nanmin(columns[c])):.1f} to "
                          f"{math.degrees(np.nanmax(columns[c])):.1f} deg" for c in joint)
        q = problem.joints.q4
        lines.append(f"joint: {spans} (limits {q.lower_deg:g} to {q.upper_deg:g} deg)"
                     + ("; q4_pose is not measured: from the bodies' headings, up to the release" if joint == [
                         "q4_pose"] else ""))
    else:
        lines.append("joint: none recorded")
    lines += notes
    return lines
