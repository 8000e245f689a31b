"""Which way each tracked frame sits on its vehicle, and which way is up.

The problem's [tracking] table says it; else the reader's defaults (an Astrobee's body
frame for bags); else it is found from the motion: bodies on a table turn about the
table's normal, so the axis every sample's rotation from the first turns about is up
(`turning_axis`), its sign as the export's frame has up (Motive Y, Vicon Z), and each
rigid body's joint axis is that up in its own axes.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from hopplan.errors import InputError
from hopplan.io.importers.tracks import PoseTrack, Tracks, fmt, unit
from hopplan.problem import Problem, VehicleTracking

UP_MIN_TURN_DEG = 5.0  # samples turned at least this much from the first tell the turning axis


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
    mean = unit(a.mean(axis=0))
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
    return VehicleTracking(link_x_axis=tuple(unit(x)), proximal_axis=tuple(local)), said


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


def tracked_frames(problem: Problem, tracks: Tracks) -> tuple[VehicleTracking, VehicleTracking, np.ndarray | None,
                                                       dict[str, str]]:
    """The tracked frames to use (the [tracking] table, else the reader's, else found from the
    motion) and the table's up direction from the motion (None where the bodies barely turn)."""
    cfg = problem.tracking
    up, spread = turning_axis([tracks.ab1, tracks.ab2])
    meta: dict[str, str] = {}
    if up is not None:
        meta["turning_axis"] = " ".join(fmt(x) for x in up) + f" (spread {spread:.2g} deg)"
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
