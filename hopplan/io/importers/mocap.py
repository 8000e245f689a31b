"""Motion-capture CSV exports: OptiTrack Motive and Vicon Tracker, one rigid body per vehicle.

Motive (CSV export 1.2x): a first row of `key,value` pairs (`Rotation Type`:
`Quaternion` or an Euler order such as `XYZ`, in degrees; `Length Units`), then
rows `Type`, `Name`, `ID`, a row naming `Rotation`/`Position` per column, and the
header `Frame,Time (Seconds),X,Y,Z,...`. Motive's frame is Y-up.

Vicon Tracker (Objects export): `Objects`, the frame rate [Hz], a row with each
object's name over its first column, the header `Frame,Sub Frame,RX,RY,RZ[,RW],TX,TY,TZ`
and a units row (`deg`/`rad`, `mm`/`m`). Four rotation columns are a quaternion;
three are helical angles (the rotation vector) or Euler angles, which the export
does not say: they are read the way that makes both objects turn about one fixed
axis, as bodies on a table do (`_vicon_angles`). Vicon's frame is Z-up.

Motive's Euler angles are intrinsic rotations in the `Rotation Type` order (scipy's
upper-case convention). Empty cells are occluded frames and stay dropped samples.
An export whose first line has more semicolons than commas is semicolon-separated,
its decimal commas read as points. Without a [tracking] table the rigid bodies' up
axis comes from the motion (importers.common), the export's up axis its sign.
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hopplan.errors import InputError
from hopplan.io.importers.frames import turning_axis
from hopplan.io.importers.tracks import PoseTrack, Tracks

LENGTH_UNITS = {"meters": 1.0, "m": 1.0, "centimeters": 0.01, "cm": 0.01, "millimeters": 0.001, "mm": 0.001}
ANGLE_UNITS = {"deg": True, "degrees": True, "rad": False, "radians": False}
HEADER_LINES = 5  # the delimiter is told from these (data rows may hold decimal commas)
DECIMAL_COMMA = re.compile(r"^[+-]?\d*,\d+([eE][+-]?\d+)?$")


def _delimiter(head: str) -> str:
    """',' or ';' (the export of a locale whose decimal separator is a comma), from the header lines."""
    return ";" if head.count(";") > head.count(",") else ","


def layout(path: Path) -> str | None:
    """'motive', 'vicon' or None from the first line of a text export."""
    try:
        with path.open(encoding="utf-8-sig", newline="") as fh:
            lines = [fh.readline() for _ in range(HEADER_LINES)]
    except UnicodeDecodeError:
        return None
    first = next(csv.reader(lines[:1], delimiter=_delimiter("".join(lines))), [])
    head = first[0].strip() if first else ""
    return {"Format Version": "motive", "Objects": "vicon"}.get(head)


def _rows(path: Path) -> list[list[str]]:
    """The export's cells, stripped; a semicolon-separated one's decimal commas read as points."""
    with path.open(encoding="utf-8-sig", newline="") as fh:
        text = fh.read()
    delimiter = _delimiter("\n".join(text.split("\n", HEADER_LINES)[:HEADER_LINES]))
    rows = [[c.strip() for c in row] for row in csv.reader(io.StringIO(text, newline=""), delimiter=delimiter)]
    if delimiter == ";":
        rows = [[c.replace(",", ".") if DECIMAL_COMMA.match(c) else c for c in row] for row in rows]
    return rows


def _block(rows: list[list[str]]) -> list[list[str]]:
    """The data rows up to the first blank one (a Vicon file may hold further sections after it)."""
    end = next((k for k, r in enumerate(rows) if not any(r)), len(rows))
    return rows[:end]


def _floats(rows: list[list[str]], col: int, path: Path, first_line: int) -> np.ndarray:
    out = np.full(len(rows), np.nan)
    for r, row in enumerate(rows):
        cell = row[col] if col < len(row) else ""
        if cell:
            try:
                out[r] = float(cell)
            except ValueError:
                raise InputError(f"{path}: row {first_line + r}, column {col + 1}: not a number ({cell!r})") from None
    return out


def _times(t: np.ndarray, path: Path, first_line: int, column: str) -> np.ndarray:
    """The time or frame column, which every data row must have."""
    empty = np.flatnonzero(~np.isfinite(t))
    if empty.size:
        raise InputError(f"{path}: row {first_line + empty[0]}: column {column} is empty")
    if t.size < 2:
        raise InputError(f"{path}: fewer than two frames")
    return t


def _rotation(angles_or_quat: np.ndarray, order: str | None, degrees: bool) -> np.ndarray:
    """Quaternions x y z w (N, 4) from quaternion columns (order None) or Euler angles; NaN rows kept."""
    out = np.full((len(angles_or_quat), 4), np.nan)
    ok = np.all(np.isfinite(angles_or_quat), axis=1)
    if order is None:
        ok &= np.linalg.norm(np.nan_to_num(angles_or_quat), axis=1) > 1e-9
        out[ok] = angles_or_quat[ok]
    elif ok.any():
        out[ok] = Rotation.from_euler(order, angles_or_quat[ok], degrees=degrees).as_quat()
    return out


def _pick(names: dict[str, list[int]], wanted: str, path: Path, vehicle: str, kind: str, kinds: str) -> list[int]:
    if wanted not in names:
        raise InputError(f"{path}: no {kind} named '{wanted}' for {vehicle} ({kinds} in the file: "
                         f"{', '.join(names) or 'none'})")
    return names[wanted]


def read_motive(path: Path, ab1: str, ab2: str) -> Tracks:
    """Both vehicles' rigid bodies from an OptiTrack Motive CSV export."""
    rows = _rows(path)
    info = dict(zip(rows[0][::2], rows[0][1::2], strict=False))
    label = {r[1]: k for k, r in enumerate(rows[:12]) if len(r) > 1 and r[1] in ("Type", "Name")}
    header = next((k for k, r in enumerate(rows[:12]) if r and r[0] == "Frame"), None)
    if header is None or set(label) != {"Type", "Name"}:
        raise InputError(f"{path}: not a Motive CSV export (no 'Type', 'Name' and 'Frame' header rows)")
    rotation = info.get("Rotation Type", "")
    units = info.get("Length Units", "").lower()
    if units not in LENGTH_UNITS:
        raise InputError(f"{path}: Length Units {info.get('Length Units')!r} is not Meters, Centimeters or "
                         "Millimeters")
    order = None if rotation == "Quaternion" else rotation.upper()
    if order is not None and (len(order) != 3 or set(order) != set("XYZ")):
        raise InputError(f"{path}: Rotation Type {rotation!r} is neither Quaternion nor an Euler order (XYZ, ...)")
    types, names, kinds, axes = rows[label["Type"]], rows[label["Name"]], rows[header - 1], rows[header]
    bodies: dict[str, list[int]] = {}
    for c in range(2, len(axes)):
        if c < len(types) and types[c] == "Rigid Body" and c < len(names):
            bodies.setdefault(names[c], []).append(c)
    data = _block(rows[header + 1:])
    t = _times(_floats(data, 1, path, header + 2), path, header + 2, "Time (Seconds)")
    tracks = []
    for vehicle, name in (("AB1", ab1), ("AB2", ab2)):
        cols = _pick(bodies, name, path, vehicle, "rigid body", "rigid bodies")
        by = {(kinds[c], axes[c]): c for c in cols}
        rot_axes = ("X", "Y", "Z", "W") if order is None else tuple(order)  # Euler angles in rotation order
        try:
            rc = [by[("Rotation", a)] for a in rot_axes]
            pc = [by[("Position", a)] for a in "XYZ"]
        except KeyError as exc:
            raise InputError(f"{path}: rigid body '{name}' has no {exc.args[0][0]} {exc.args[0][1]} column") from None
        rot = np.column_stack([_floats(data, c, path, header + 2) for c in rc])
        pos = np.column_stack([_floats(data, c, path, header + 2) for c in pc]) * LENGTH_UNITS[units]
        tracks.append(PoseTrack(f"{vehicle} rigid body '{name}' in {path}", t, pos,
                                _rotation(rot, order, degrees=True)))
    return Tracks(tracks[0], tracks[1], f"hopplan import of Motive export {path} ({ab1} as AB1, {ab2} as AB2)",
                  up_axis="y",
                  extra_meta={"rotation": f"{rotation} ({'quaternion' if order is None else 'Euler, deg'})"})


def _object_name(cell: str) -> str:
    """A Vicon object column's name: 'FSS1', 'FSS1:FSS1' or 'Global Angle FSS1:FSS1' all give 'FSS1'."""
    return cell.split()[-1].split(":")[0] if cell.split() else ""


def read_vicon(path: Path, ab1: str, ab2: str) -> Tracks:
    """Both vehicles' objects from a Vicon Tracker CSV export (Objects)."""
    rows = _rows(path)
    if len(rows) < 5 or not rows[1] or not rows[3] or rows[3][0] != "Frame":
        raise InputError(f"{path}: not a Vicon Objects export (rows: Objects, rate, names, 'Frame,...', units)")
    try:
        rate_hz = float(rows[1][0])
    except ValueError:
        raise InputError(f"{path}: row 2: frame rate {rows[1][0]!r} is not a number [Hz]") from None
    names, axes, units = rows[2], rows[3], rows[4]
    objects: dict[str, list[int]] = {}
    current = None
    for c in range(2, len(axes)):
        if c < len(names) and names[c]:
            current = _object_name(names[c])
        if current is not None and axes[c]:
            objects.setdefault(current, []).append(c)
    data = _block(rows[5:])
    frame = _times(_floats(data, 0, path, 6), path, 6, "Frame")
    read = []  # per vehicle: label, position, rotation columns, degrees (None: a quaternion)
    for vehicle, name in (("AB1", ab1), ("AB2", ab2)):
        by = {axes[c]: c for c in _pick(objects, name, path, vehicle, "object", "objects")}
        missing = [a for a in ("RX", "RY", "RZ", "TX", "TY", "TZ") if a not in by]
        if missing:
            raise InputError(f"{path}: object '{name}' has no {', '.join(missing)} column(s)")
        quat = "RW" in by
        rc = [by[a] for a in (("RX", "RY", "RZ", "RW") if quat else ("RX", "RY", "RZ"))]
        scale = []
        for c in (by["TX"], by["TY"], by["TZ"]):
            unit = units[c].lower() if c < len(units) else ""
            if unit not in LENGTH_UNITS:
                raise InputError(f"{path}: row 5, column {c + 1}: length unit {unit!r} is not mm or m")
            scale.append(LENGTH_UNITS[unit])
        unit = units[rc[0]].lower() if rc[0] < len(units) else ""
        if not quat and unit not in ANGLE_UNITS:
            raise InputError(f"{path}: row 5, column {rc[0] + 1}: angle unit {unit!r} is not deg or rad")
        rot = np.column_stack([_floats(data, c, path, 6) for c in rc])
        pos = np.column_stack([_floats(data, c, path, 6) for c in (by["TX"], by["TY"], by["TZ"])]) * scale
        read.append((f"{vehicle} object '{name}' in {path}", pos, rot, None if quat else ANGLE_UNITS[unit]))
    if read[0][3] is None:
        quats, said = [_rotation(rot, None, degrees=False) for _, _, rot, _ in read], "quaternion"
    else:
        quats, said = _vicon_angles(path, [(rot, deg) for _, _, rot, deg in read], frame / rate_hz)
    tracks = [PoseTrack(label, frame / rate_hz, pos, q) for (label, pos, _, _), q in zip(read, quats, strict=True)]
    return Tracks(tracks[0], tracks[1], f"hopplan import of Vicon export {path} ({ab1} as AB1, {ab2} as AB2)",
                  up_axis="z", extra_meta={"rotation": said})


def _helical(angles: np.ndarray, degrees: bool) -> np.ndarray:
    """Quaternions from helical angles (the rotation vector: axis times angle); NaN rows kept."""
    out = np.full((len(angles), 4), np.nan)
    ok = np.all(np.isfinite(angles), axis=1)
    out[ok] = Rotation.from_rotvec(angles[ok], degrees=degrees).as_quat()
    return out


VICON_ANGLES = {  # how Vicon Tracker can write three rotation columns
    "helical": lambda a, deg: _helical(a, deg),
    "Euler XYZ": lambda a, deg: _rotation(a, "XYZ", deg),
    "Euler xyz (fixed axes)": lambda a, deg: _rotation(a, "xyz", deg),
}


def _vicon_angles(path: Path, columns: list[tuple[np.ndarray, bool]], t: np.ndarray) -> tuple[list[np.ndarray], str]:
    """Three rotation columns read the way that makes both objects turn about one fixed axis, as
    bodies on a table do (the export does not say which it wrote). Readings that agree within a
    degree are one; where the motion cannot tell them apart, an InputError."""
    readings = {name: [f(a, deg) for a, deg in columns] for name, f in VICON_ANGLES.items()}
    spread = {}
    for name, quats in readings.items():
        spread[name] = turning_axis([PoseTrack(name, t, np.zeros((t.size, 3)), q) for q in quats])[1]
    best = min(spread, key=lambda k: spread[k] if np.isfinite(spread[k]) else np.inf)
    for name, quats in readings.items():
        if name == best:
            continue
        differ = max(_angle_between(a, b) for a, b in zip(quats, readings[best], strict=True))
        if differ > 1.0 and not spread[name] > 2.0 * spread[best] + 0.5:
            raise InputError(f"{path}: the rotation columns read as {best} and as {name} differ by up to "
                             f"{differ:.0f} deg, and the motion does not tell which the export wrote (turning axis "
                             f"spread {spread[best]:.2g} vs {spread[name]:.2g} deg); export quaternions (RX RY RZ RW)")
    return readings[best], f"{best} (the reading whose bodies turn about one axis: spread {spread[best]:.2g} deg)"


def _angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """The largest angle [deg] between two quaternion tracks' rotations, over rows both have."""
    ok = np.all(np.isfinite(a), axis=1) & np.all(np.isfinite(b), axis=1)
    if not ok.any():
        return 0.0
    return float(np.degrees(np.max((Rotation.from_quat(a[ok]).inv() * Rotation.from_quat(b[ok])).magnitude())))
