"""From a testbed's 3-D tracks to a recording: one clock, body CoMs, the arm's motion plane.

Readers (rosbag.py, mocap.py) hand over a `Tracks` (tracks.py). `assemble` turns it
into recording columns (docs/recordings.md):

- body CoM: each tracked frame sits on its body as frames.py finds it (the [tracking]
  table, else the reader's defaults, else the motion's up axis): the CoM at
  `com_offset_m`, the body link's x axis along `link_x_axis` (docs/physics.md).
- plane: the normal is AB1's proximal joint axis at the first sample; in-plane
  axes are the source's x axis (or y, if x is near the normal) made normal to it,
  and n x e1. What leaves that plane (CoM height change, tilt of each vehicle's
  joint axis) is measured and written into the header, never silently dropped.
- clocks: two robots stamp with two clocks; AB2's offset is estimated from the rigid
  stack before the release and taken out (clocks.py). The recording runs over the
  time both vehicles and the joint telemetry are present, on AB1's pose samples; AB2
  and the joint are interpolated to those times (quaternions by slerp), setpoints held
  from the last one sent and, before the first, at the rest value.
- release: the first gripper goal that opens it (a goal sent once counts), else the
  gripper's own opening in its telemetry.
- without joint data, `q4_pose`: q4 from the bodies' headings up to the release.
- checks.py refuses what cannot be a hop on a table and writes the summary.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from hopplan.errors import InputError
from hopplan.io.importers.checks import MIN_RATE_HZ, check_geometry, check_joint, rate_hz, summary
from hopplan.io.importers.clocks import align
from hopplan.io.importers.frames import tracked_frames
from hopplan.io.importers.tracks import (
    Imported,
    PoseTrack,
    Series,
    Tracks,
    body_axes,
    fmt,
    plane_basis,
    resample_pose,
    resample_series,
    unit,
)
from hopplan.io.recording import q4_from_poses, unwrap
from hopplan.problem import Problem

__all__ = ["Imported", "PoseTrack", "Series", "Tracks", "assemble"]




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


def _angle(explicit: float | None, measured: float, missing: str) -> float:
    if explicit is not None:
        return explicit
    if not math.isfinite(measured):
        raise InputError(missing)
    return measured


def assemble(problem: Problem, tracks: Tracks, *, start_angle_rad: float | None = None,
             release_angle_rad: float | None = None, release_time_s: float | None = None) -> Imported:
    """Recording columns, metadata and summary from a reader's tracks (see the module docstring).

    `release_time_s` (on the output clock, t = 0 at the first sample) overrides the
    gripper command; the angles override what the joint's setpoints or telemetry say.
    """
    cfg = problem.tracking
    spec1, spec2, up, meta = tracked_frames(problem, tracks)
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
    basis = plane_basis(first1.apply(unit(spec1.proximal_axis)))
    e1, e2, n = basis

    if tracks.own_clocks:
        given = None if release_time_s is None else (ab1.t[ab1.valid][0] + release_time_s, "")
        release_s = given or _release(tracks, ab1.t[ab1.valid][0])
        ab2, meta["clock_offset_ab2_s"], note = align(ab1, ab2, spec1, spec2, basis, q4s,
                                                      None if release_s is None else release_s[0])
        notes.append(note)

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
        com, xaxis, axis = body_axes(rot, pos, spec)
        columns[f"{name}_x"], columns[f"{name}_y"] = com @ e1, com @ e2
        theta = np.arctan2(xaxis @ e2, xaxis @ e1)
        theta[~good] = np.nan
        columns[f"{name}_theta"] = unwrap(theta)
        height = com[good] @ n
        tilt = np.degrees(np.arccos(np.clip(np.abs(axis[good] @ n), 0.0, 1.0)))  # either way up
        geometry[name] = (float(np.max(np.abs(height - height[0]))), float(np.max(tilt)), com[good][0])
        meta[f"out_of_plane_{name}_m"] = fmt(geometry[name][0])
        meta[f"tilt_{name}_deg"] = fmt(geometry[name][1])
        meta[f"dropped_samples_{name}"] = str(int(np.count_nonzero(~good)))
        rate = rate_hz(track.t[track.valid & (track.t >= lo) & (track.t <= hi)])
        if rate < MIN_RATE_HZ:
            raise InputError(f"{track.label}: {rate:.3g} Hz: too sparse to follow a toss (at least "
                             f"{MIN_RATE_HZ:g} Hz)")
    check_geometry(problem, geometry, up, n)

    if q4s is not None:
        columns["q4"] = resample_series(q4s, times, hold=False)
    cmd_note, rest_cmd = None, None
    if cmds is not None:
        columns["q4_cmd"], rest_cmd, cmd_note = _held_command(cmds, q4s, times, problem)

    release_how = "--release-time"
    if release_time_s is None and (found := _release(tracks, times[0])) is not None:
        release_time_s, release_how = found[0] - times[0], found[1]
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
    check_joint(problem, columns, start, release)
    pose_note = None
    if "q4" not in columns and "q4_cmd" not in columns and release_time_s is not None:
        columns["q4_pose"], pose_note = _q4_from_poses(columns, start, release_time_s)
    head = {
        "problem": problem.name,
        "start_angle_deg": fmt(math.degrees(start)),
        "release_angle_deg": fmt(math.degrees(release)),
    }
    if release_time_s is not None:
        head["release_time"] = f"{release_time_s:.6f}"
        head["release_source"] = release_how
    head["source"] = tracks.source
    head["time_origin_s"] = f"{(tracks.clock_origin_ns + round(times[0] * 1e9)) * 1e-9:.6f}"
    head["plane_normal"] = " ".join(fmt(x) for x in n)
    if cmd_note:
        head["q4_cmd_rest"] = cmd_note
    if pose_note:
        head["q4_pose"] = pose_note
    meta = {**head, **meta, **tracks.extra_meta}
    lines = summary(columns, meta, ab1, ab2, q4s, cmds, problem, notes, (lo, hi))
    return Imported(columns, meta, tuple(lines))


def _release(tracks: Tracks, t0: float) -> tuple[float, str] | None:
    """The release after t0 on the source clock and where it came from: the gripper goals, else its
    telemetry; None without either."""
    for series, find in ((tracks.gripper, _release_from_goals), (tracks.gripper_state, _release_from_state)):
        if series is not None and series.t.size and (found := find(series, t0)) is not None:
            return found[0], f"{found[1]} ({series.label})"
    return None


def _q4_from_poses(columns: dict[str, np.ndarray], start: float, release_s: float) -> tuple[np.ndarray, str]:
    """q4_pose (recording.q4_from_poses) and its header note."""
    q, rest_end = q4_from_poses(columns["t"], columns["ab1_theta"], columns["ab2_theta"], start, release_s)
    return q, (f"not measured: AB1's q4 from the bodies' headings, the start angle plus the change of ab2_theta - "
               f"ab1_theta since the rest (t < {rest_end:.3f} s), q5 and q6 held; up to the release only")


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
