"""What an import refuses as no hop on a table, and the summary a user checks."""

from __future__ import annotations

import math

import numpy as np

from hopplan.errors import InputError
from hopplan.io.importers.tracks import PoseTrack, Series
from hopplan.problem import Problem

MIN_RATE_HZ = 5.0  # a pose stream sparser than this cannot follow a toss
MAX_TILT_DEG = 20.0  # a joint axis further than this from the plane normal: wrong axes, not a table
MAX_OUT_OF_PLANE_M = 0.05  # a body rising or sinking more than this is not on an air bearing
LIMIT_SLACK_DEG = 5.0  # q4 this far beyond its limits: a wrong sign or offset in [tracking]


def rate_hz(t: np.ndarray) -> float:
    """A stream's usual rate [Hz]: one over its median sample spacing (NaN with fewer than two samples)."""
    return 1.0 / float(np.median(np.diff(t))) if t.size > 1 else math.nan


def reach_m(problem: Problem) -> float:
    """The most the two body CoMs can be apart while gripping one handrail (arms straight)."""
    L = problem.links
    return (L.L1.length_m / 2 + math.hypot(*L.L1.joint_offset_m) + L.L2.length_m + L.L3.length_m
            + L.L4.length_m / 2 + math.hypot(*L.L4.joint_offset_m))


def check_geometry(problem: Problem, geometry: dict, up: np.ndarray | None, n: np.ndarray) -> None:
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
    reach = reach_m(problem)
    if apart > 1.2 * reach + 0.05:
        raise InputError(f"the two bodies are {apart:.3g} m apart at the start, but gripping one handrail they "
                         f"are at most {reach:.3g} m apart ({problem.label}): wrong rigid bodies, namespaces or "
                         "bags?")


def check_joint(problem: Problem, columns: dict[str, np.ndarray], start: float, release: float) -> None:
    """An InputError if q4 or its setpoint lies beyond the q4 limits by more than LIMIT_SLACK_DEG (the sign
    or offset of the joint in [tracking] is wrong), or the start or release angle does."""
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


def summary(columns: dict[str, np.ndarray], meta: dict[str, str], ab1: PoseTrack, ab2: PoseTrack,
            q4s: Series | None, cmds: Series | None, problem: Problem, notes: list[str],
            window: tuple[float, float]) -> list[str]:
    """Lines a user checks: rates, duration, plane, release, joint range, what was decided."""
    lo, hi = window
    t = columns["t"]

    def rate(label: str, ts: np.ndarray) -> str:
        inside = ts[(ts >= lo - 1e-9) & (ts <= hi + 1e-9)]
        return f"{label} {rate_hz(inside):.4g} Hz" if inside.size > 1 else f"{label} (no samples)"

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
