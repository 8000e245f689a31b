"""The recording format (hopplan-recording v1, docs/recordings.md): read, check, write.

A testbed's recording and the simulator's output are the same kind of file, so
everything downstream reads one format. Reading checks what a run needs and
reports the first fault as one InputError naming the file and the row or column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from hopplan.errors import InputError
from hopplan.io.output import atomic_path, check_input
from hopplan.problem import MAX_ANGLE_DEG, Problem

FORMAT_VERSION = "1"
POSE_COLUMNS = ("ab1_x", "ab1_y", "ab1_theta", "ab2_x", "ab2_y", "ab2_theta")  # each vehicle body's pose
REQUIRED_COLUMNS = ("t", *POSE_COLUMNS)
OPTIONAL_COLUMNS = ("q4", "q4_cmd")
ANGLE_COLUMNS = ("ab1_theta", "ab2_theta", "q4", "q4_cmd")
REQUIRED_META = ("hopplan-recording", "problem", "start_angle_deg", "release_angle_deg")


@dataclass(frozen=True, eq=False)
class Recording:
    """One hop run: metadata and columns (SI, radians, angles unwrapped; NaN = dropped sample)."""

    meta: dict[str, str]
    columns: dict[str, np.ndarray]
    path: Path | None = field(default=None)

    @property
    def t(self) -> np.ndarray:
        """Sample times [s], strictly increasing."""
        return self.columns["t"]

    @property
    def label(self) -> str:
        """The file name for messages (or 'recording' for one built in memory)."""
        return str(self.path) if self.path else "recording"

    def has(self, column: str) -> bool:
        """Whether `column` is present with at least one sample."""
        return column in self.columns and bool(np.any(np.isfinite(self.columns[column])))

    def _float_meta(self, key: str) -> float | None:
        if key not in self.meta:
            return None
        try:
            return float(self.meta[key])
        except ValueError:
            raise InputError(f"{self.label}: metadata {key}: not a number ({self.meta[key]!r})") from None

    @property
    def start_angle_rad(self) -> float:
        """The commanded q4 start angle [rad] (header start_angle_deg)."""
        return math.radians(self._float_meta("start_angle_deg"))

    @property
    def release_angle_rad(self) -> float:
        """The commanded q4 release angle [rad] (header release_angle_deg)."""
        return math.radians(self._float_meta("release_angle_deg"))

    @property
    def release_time_s(self) -> float | None:
        """When the gripper was commanded open [s, the clock of t], if the header says."""
        return self._float_meta("release_time")


def _parse(text: str, label: str) -> tuple[dict[str, str], list[str], list[list[str]], int]:
    meta: dict[str, str] = {}
    lines = text.splitlines()
    k = 0
    while k < len(lines) and (lines[k].startswith("#") or not lines[k].strip()):
        body = lines[k][1:].strip()
        if ":" in body:
            key, value = body.split(":", 1)
            meta[key.strip()] = value.strip()
        k += 1
    if k == len(lines):
        raise InputError(f"{label}: no header row (a line of column names after the # metadata)")
    rows = list(csv.reader(io.StringIO("\n".join(lines[k:]))))
    header = [h.strip() for h in rows[0]]
    named = [h for h in header if h]
    if named and all(_is_number(h) for h in named):
        raise InputError(f"{label}: no header row: line {k + 1} is numbers, not column names (the first line "
                         f"after the # metadata names the columns: {','.join(REQUIRED_COLUMNS)}, ...)")
    return meta, header, rows[1:], k + 1


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def read_recording(path: str | Path) -> Recording:
    """Read and check a recording; the first fault is one InputError naming row or column."""
    path = Path(path)
    label = str(path)
    check_input(path, "recording")
    try:
        text = path.read_text(encoding="utf-8-sig")  # a spreadsheet's byte-order mark is no fault
    except FileNotFoundError:
        raise InputError(f"{label}: no such recording") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{label}: cannot read: {exc}") from None
    meta, header, rows, header_line = _parse(text, label)
    for key in REQUIRED_META:
        if key not in meta:
            raise InputError(f"{label}: metadata '# {key}: ...' is missing")
    if meta["hopplan-recording"] != FORMAT_VERSION:
        raise InputError(f"{label}: hopplan-recording version {meta['hopplan-recording']!r} is not "
                         f"{FORMAT_VERSION}")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise InputError(f"{label}: missing column(s) {', '.join(missing)} in the header row")
    if len(set(header)) != len(header):
        raise InputError(f"{label}: a column name appears twice in the header row")
    data = np.full((len(rows), len(header)), np.nan)
    for r, row in enumerate(rows):
        line = header_line + 1 + r
        if len(row) != len(header):
            raise InputError(f"{label}: row {line} has {len(row)} cells, the header has {len(header)}")
        for c, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    data[r, c] = value = float(cell)
                except ValueError:
                    raise InputError(f"{label}: row {line}, column {header[c]}: not a number "
                                     f"({cell!r})") from None
                if not math.isfinite(value):
                    raise InputError(f"{label}: row {line}, column {header[c]}: {cell} is not a finite number "
                                     f"(leave the cell empty for a dropped sample)")
    columns = {name: data[:, c] for c, name in enumerate(header)}
    t = columns["t"]
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise InputError(f"{label}: row {header_line + 1 + bad[0]}: column t is empty")
    step = np.flatnonzero(np.diff(t) <= 0)
    if step.size:
        raise InputError(f"{label}: row {header_line + 2 + step[0]}: time t = {t[step[0] + 1]:g} does "
                         f"not increase (previous {t[step[0]]:g})")
    if len(rows) < MIN_SAMPLES:
        raise InputError(f"{label}: {len(rows)} sample(s): a recording holds the rest segment and the toss, at "
                         f"least {MIN_SAMPLES} samples")
    _check_cells(label, columns, header_line)
    for name in ANGLE_COLUMNS:
        if name in columns:
            columns[name] = unwrap(columns[name])
    rec = Recording(meta, columns, path)
    _check_meta(rec)
    return rec


def _check_meta(rec: Recording) -> None:
    """The header's numbers checked like the data: finite, angles in degrees, the release within the samples."""
    label, t = rec.label, rec.t
    for key in ("start_angle_deg", "release_angle_deg", "release_time"):
        value = rec._float_meta(key)
        if value is not None and not math.isfinite(value):
            raise InputError(f"{label}: metadata {key}: {rec.meta[key]} is not a finite number")
    for key in ("start_angle_deg", "release_angle_deg"):
        if abs(rec._float_meta(key)) > MAX_ANGLE_DEG:
            raise InputError(f"{label}: metadata {key}: {rec.meta[key]} deg is more than a turn")
    start = rec._float_meta("start_angle_deg")
    joint = next((rec.columns[c] for c in ("q4_cmd", "q4") if rec.has(c)), None)
    q0 = float(joint[np.isfinite(joint)][0]) if joint is not None else math.nan
    if abs(start - q0) < RADIANS_MATCH and abs(math.radians(start) - q0) > 2 * RADIANS_MATCH:
        raise InputError(f"{label}: metadata start_angle_deg: {rec.meta['start_angle_deg']} looks like radians "
                         f"(the joint starts at {q0:.4g} rad = {math.degrees(q0):.4g} deg); give it in degrees")
    release = rec.release_time_s
    if release is not None and not t[0] < release < t[-1]:
        raise InputError(f"{label}: metadata release_time: {release:g} s is not within the samples "
                         f"({t[0]:g} to {t[-1]:g} s)")


def check_problem(rec: Recording, problem: Problem, *, other_problem: bool = False) -> list[str]:
    """Check a recording against the problem file it is read with; return the warnings to show.

    The header's problem must name `problem` (else an InputError, or with `other_problem`
    a warning), and its start and release angles must lie within the q4 joint limits.
    """
    warnings = []
    named = rec.meta["problem"]
    if named != problem.name:
        if not other_problem:
            raise InputError(f"{rec.label}: the header says problem: {named}, but the problem file is "
                             f"{problem.label} ({problem.name}); give --problem problems/{named}.toml, or "
                             f"--other-problem to diagnose against it anyway")
        warnings.append(f"the recording's header says problem: {named}; it is diagnosed against "
                        f"{problem.name} (--other-problem)")
    for key in ("start_angle_deg", "release_angle_deg"):
        problem.check_q4(math.radians(rec._float_meta(key)), f"{rec.label}: metadata {key}")
    return warnings


MIN_SAMPLES = 16  # the rest segment (8 samples at least) and the toss
RADIANS_MATCH = 0.05  # [rad]: a start angle this close to the joint's first value in radians was given in radians
MAX_GAP_S = 0.5  # a longer run of empty cells in a required column is a fault, not a dropped sample
MAX_EMPTY_FRACTION = 0.2
DEGREE_LIMIT = {"q4": 2.0 * math.pi, "q4_cmd": 2.0 * math.pi, "ab1_theta": 4.0 * math.pi,
                "ab2_theta": 4.0 * math.pi}  # [rad]: beyond this the column is in degrees ...
HEADINGS = ("ab1_theta", "ab2_theta")  # ... unless it is an unwrapped heading of a long, slow coast:
MAX_TURN_PER_S = math.tau  # [rad/s]: no body of a hop turns a revolution in a second, as degrees would


def _check_cells(label: str, columns: dict[str, np.ndarray], header_line: int) -> None:
    """Empty runs that are more than dropped samples, and angles that are clearly in degrees."""
    t = columns["t"]
    for name in (*REQUIRED_COLUMNS[1:], *OPTIONAL_COLUMNS):
        if name not in columns:
            continue
        empty = ~np.isfinite(columns[name])
        if name in OPTIONAL_COLUMNS and empty.all():
            continue
        if empty.mean() > MAX_EMPTY_FRACTION:
            raise InputError(f"{label}: column {name}: {empty.sum()} of {empty.size} cells are empty")
        edges = np.flatnonzero(np.diff(np.concatenate([[0], empty.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            span = t[min(b, t.size - 1)] - t[max(a - 1, 0)]
            if span > MAX_GAP_S:
                raise InputError(f"{label}: column {name}: rows {header_line + 1 + a} to {header_line + b} "
                                 f"are empty ({span:.2f} s without a sample; at most {MAX_GAP_S:g} s is a "
                                 f"dropped sample)")
    for name, limit in DEGREE_LIMIT.items():
        if name in columns and np.nanmax(np.abs(columns[name]), initial=0.0) > limit:
            if name in HEADINGS and not _turns_like_degrees(t, columns[name]):
                continue
            k = int(np.nanargmax(np.abs(columns[name])))
            raise InputError(f"{label}: row {header_line + 1 + k}, column {name}: {columns[name][k]:g} looks like "
                             f"degrees; angles in a recording are radians")


def _turns_like_degrees(t: np.ndarray, heading: np.ndarray) -> bool:
    """A heading beyond the limit is degrees if it starts beyond a revolution (an unwrapped heading
    starts within one) or turns more than a revolution within a second somewhere."""
    ok = np.isfinite(heading)
    t, heading = t[ok], heading[ok]
    if heading.size == 0:
        return False
    later = np.searchsorted(t, t + 1.0).clip(max=t.size - 1)  # the sample a second on (or the last)
    return bool(abs(heading[0]) > math.tau or np.max(np.abs(heading[later] - heading)) > MAX_TURN_PER_S)


def diff_noise(x: np.ndarray) -> float:
    """A signal's noise from its second differences, robust, over its finite samples (0 with fewer
    than three): smooth motion at 100 Hz has almost none of its own."""
    d2 = np.diff(x[np.isfinite(x)], 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0)) if d2.size else 0.0


def q4_from_poses(t: np.ndarray, ab1_theta: np.ndarray, ab2_theta: np.ndarray, start_rad: float,
                  release_s: float) -> tuple[np.ndarray, float]:
    """AB1's q4 [rad] from the bodies' headings where no joint is recorded (the `q4_pose` column), and
    the end of the rest it is referred to [s].

    While both grip the handrail, AB2's heading - AB1's = q4 + q5 + q6 with q5 + q6 held, so q4 is
    the start angle plus that difference's change since the rest (the samples before it first leaves
    its start by 5 noise levels, at least 0.5 deg). Up to the release only (NaN after): past it the
    difference says nothing of q4."""
    rel = ab2_theta - ab1_theta
    ok = np.isfinite(rel)
    moved = np.abs(rel - np.nanmedian(rel[ok][:10])) > max(5.0 * diff_noise(rel), math.radians(0.5))
    rest = ok & (np.cumsum(moved) == 0)
    if rest.sum() < 3:
        rest = ok & (np.arange(t.size) < 10)
    q = start_rad + rel - float(np.mean(rel[rest]))
    q[t > release_s] = np.nan
    return q, float(t[rest][-1])


def unwrap(angle: np.ndarray) -> np.ndarray:
    """Unwrap an angle column at +-pi, stepping over dropped (NaN) samples."""
    out = angle.copy()
    ok = np.isfinite(angle)
    out[ok] = np.unwrap(angle[ok])
    return out


def write_recording(path: str | Path, columns: dict[str, np.ndarray], meta: dict[str, object]) -> None:
    """Write a recording: `# key: value` metadata, then the columns (required ones first)."""
    names = [c for c in REQUIRED_COLUMNS + OPTIONAL_COLUMNS if c in columns]
    names += [c for c in columns if c not in names]
    head = {"hopplan-recording": FORMAT_VERSION, **meta}
    data = np.column_stack([np.asarray(columns[c], dtype=float) for c in names])
    with atomic_path(path) as tmp, tmp.open("w", encoding="utf-8", newline="") as fh:
        for key, value in head.items():
            fh.write(f"# {key}: {value}\n")
        fh.write(",".join(names) + "\n")
        # 9 digits; the clock enough more to keep 0.1 us where it counts from far off (an epoch's seconds)
        span = float(np.nanmax(np.abs(data[:, 0]), initial=1.0))
        digits = [max(9, 7 + math.ceil(math.log10(max(span, 1.0))))] + [9] * (len(names) - 1)
        row_format = ",".join(f"%.{d}g" for d in digits) + "\n"  # the text of f"{x:.{d}g}", a row at a time
        finite = np.isfinite(data).all(axis=1)
        for row, whole in zip(data.tolist(), finite.tolist()):
            fh.write(row_format % tuple(row) if whole else
                     ",".join("" if not math.isfinite(x) else f"{x:.{d}g}" for x, d in zip(row, digits)) + "\n")
