"""A calibrated problem file: the input problem plus what a recording showed (`diagnose --calibrated`).

Each named effect becomes the problem-file value that stands for it (`KEYS`); the diagnosis fits
an effect on top of the problem file's own [physics] and latency, so tilt, drag, impulse and
latency are the file's value plus the fitted one. A found body mass replaces the link's mass and
keeps its inertia: the diagnosis fits the mass with the inertia held (a ballast at the body's
CoM), and the recording cannot tell a ballast from a denser body, so the file says only what was
fitted. The servo model's parameters come from the servo fit (hopplan.diagnose.servofit), which
also stands for a servo slowdown. What the recording shows that is not physics (a time offset of its joint
columns) is reported, not written. Every changed value carries its 95 % interval and the
recording as a TOML comment, and `sources` lists them. The file keeps the input's text and
comments (tomlkit) and is validated as a problem file before it is written.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from hopplan.diagnose.search import Diagnosis
from hopplan.diagnose.servofit import ServoFit, fit_servo
from hopplan.errors import HopplanError, RunFailedError
from hopplan.io.output import atomic_path
from hopplan.model import BODY_LINK, HopModel
from hopplan.problem import Problem, parse_problem

Interval = tuple[float, float]


@dataclass(frozen=True)
class Value:
    """One calibrated problem-file value: its key path, the value (a number or a pair), and the
    95 % interval of each component."""

    key: tuple[str, ...]  # e.g. ("physics", "tilt_m_s2")
    value: float | tuple[float, ...]
    ci95: tuple[Interval, ...]
    unit: str
    source: str  # what it was found by: an effect's label, "servo fit"

    @property
    def name(self) -> str:
        """The dotted key, e.g. physics.tilt_m_s2."""
        return ".".join(self.key)


@dataclass(frozen=True)
class Calibration:
    """What a recording changes in its problem file, and what it showed that is not written."""

    recording: str
    values: tuple[Value, ...]
    reported: tuple[str, ...] = ()  # found, not written (artefacts of the recording), with why
    servo: ServoFit | str | None = field(default=None, repr=False)  # the fit, or why there is none

    def to_json(self, path: Path) -> dict:
        """For the diagnosis's JSON: the file, each value with its interval, what was not written."""
        return {"file": str(path), "recording": self.recording,
                "values": {v.name: {"value": list(v.value) if isinstance(v.value, tuple) else v.value,
                                    "ci95": [list(c) for c in v.ci95], "unit": v.unit, "from": v.source}
                           for v in self.values},
                "reported": list(self.reported),
                "servo": (self.servo if isinstance(self.servo, str) or self.servo is None else
                          {"model": self.servo.model, "rms_before_deg": math.degrees(self.servo.rms_before_rad),
                           "rms_after_deg": math.degrees(self.servo.rms_after_rad), "samples": self.servo.samples})}


def _shifted(base: float | tuple[float, ...], fit: dict[str, float], ci: dict[str, Interval],
             names: tuple[str, ...]) -> tuple[float | tuple[float, ...], tuple[Interval, ...]]:
    """The problem file's value plus the fitted one (component-wise), and the interval likewise."""
    bases = base if isinstance(base, tuple) else (base,)
    values = tuple(b + fit[n] for b, n in zip(bases, names, strict=True))
    cis = tuple((b + ci[n][0], b + ci[n][1]) for b, n in zip(bases, names, strict=True))
    return (values if isinstance(base, tuple) else values[0]), cis


Mapper = Callable[[Problem, str, dict[str, float], dict[str, Interval]], list[Value]]


def _added(key: tuple[str, ...], names: tuple[str, ...], unit: str) -> Mapper:
    """An effect that adds to a problem-file value (tilt, drag, impulse, latency)."""

    def values(problem: Problem, label: str, fit: dict[str, float], ci: dict[str, Interval]) -> list[Value]:
        base = getattr(getattr(problem, key[0]), key[1])
        value, cis = _shifted(tuple(base) if isinstance(base, tuple) else base, fit, ci, names)
        return [Value(key, value, cis, unit, label)]

    return values


def _mass(problem: Problem, label: str, fit: dict[str, float], ci: dict[str, Interval]) -> list[Value]:
    """The body's fitted mass; its inertia is kept, as the diagnosis fitted it (a ballast at the CoM)."""
    link = BODY_LINK[label.removeprefix("mass_error(").removesuffix(")")]
    return [Value(("links", link, "mass_kg"), fit["mass_kg"], (ci["mass_kg"],), "kg",
                  f"{label}; inertia_kg_m2 kept, as fitted")]


def _spring(problem: Problem, label: str, fit: dict[str, float], ci: dict[str, Interval]) -> list[Value]:
    return [Value(("physics", "q6_stiffness_n_m_rad"), fit["k"], (ci["k"],), "N m/rad", label),
            Value(("physics", "q6_damping_n_m_s_rad"), fit["c"], (ci["c"],), "N m s/rad", label)]


# Effect name -> the problem-file values that stand for it.
KEYS: dict[str, Mapper] = {
    "table_tilt": _added(("physics", "tilt_m_s2"), ("ax", "ay"), "m/s^2"),
    "drag": _added(("physics", "drag_per_s"), ("c",), "1/s"),
    "release_impulse": _added(("physics", "release_impulse_n_s"), ("jx", "jy"), "N s"),
    "release_delay": _added(("gripper", "latency_s"), ("dt",), "s"),
    "mass_error": _mass,
    "coupling_compliance": _spring,
}
# Effect name -> why it is reported and not written.
NOT_WRITTEN = {"time_offset": "an artefact of the recording (its joint columns' clock), not physics"}


def calibrate(diagnosis: Diagnosis) -> Calibration:
    """The problem-file values for the diagnosis's named effects, then the servo fitted on the
    problem with those values (its masses and gripper latency are the load and release it flies)."""
    d, problem = diagnosis, diagnosis.prepared.problem
    values: list[Value] = []
    slowdown: list[str] = []
    reported: list[str] = []
    for e in d.named_effects:
        fit, ci = d.chosen.values[e.label], d.chosen.ci95[e.label]
        found = f"{e.label} ({', '.join(f'{p} = {v:.4g} {d.chosen.units[e.label][p]}' for p, v in fit.items())})"
        if e.name in KEYS:
            values += KEYS[e.name](problem, e.label, fit, ci)
        elif e.name == "servo_slowdown":
            slowdown.append(found)
        else:
            reported.append(f"{found}: not written: {NOT_WRITTEN.get(e.name, 'the problem file has no key for it')}")
    partial = Calibration(d.prepared.recording.label, tuple(values))
    servo = fit_servo(d.prepared, HopModel(parse_problem(problem_text(problem, partial), problem.path)))
    if isinstance(servo, ServoFit):
        values += [Value(("servo", servo.model, k), v, (servo.ci95[k],), _SERVO_UNITS[k], "servo fit")
                   for k, v in servo.values.items()]
        reported += [f"{s}: written as the servo fit" for s in slowdown]
    else:
        reported += [f"{s}: not written: a slowdown is no servo model's parameter, and the servo could not "
                     f"be fitted" for s in slowdown]
    return Calibration(d.prepared.recording.label, tuple(values), tuple(reported), servo)


_SERVO_UNITS = {"kp_n_m_rad": "N m/rad", "kd_n_m_s_rad": "N m s/rad", "gain_n_m_s_rad": "N m s/rad",
                "max_rate_rad_s": "rad/s"}


def _round(x: float) -> float:
    return float(f"{x:.6g}")


def _comment(v: Value, recording: str) -> str:
    spans = ", ".join(f"[{_round(lo):g}, {_round(hi):g}]" for lo, hi in v.ci95)
    return f"calibrated: 95 % {spans} {v.unit}; from {Path(recording).name} ({v.source})"


def problem_text(problem: Problem, cal: Calibration) -> str:
    """The calibrated problem file's text: the input's, with each calibrated value set and commented,
    and `sources` extended. Raises a HopplanError where the result is not a valid problem file."""
    import tomlkit

    assert problem.path is not None, "a calibrated problem starts from a problem file"
    doc = tomlkit.parse(problem.path.read_text(encoding="utf-8"))
    for v in cal.values:
        table = doc
        for part in v.key[:-1]:
            if part not in table:
                table[part] = tomlkit.table()
            table = table[part]
        item = tomlkit.item([_round(x) for x in v.value] if isinstance(v.value, tuple) else _round(v.value))
        item.comment(_comment(v, cal.recording))
        item.trivia.comment_ws = "  "
        table[v.key[-1]] = item
    doc["sources"] = tomlkit.string(_sources(str(doc.get("sources", "")), cal), multiline=True)
    text = tomlkit.dumps(doc)
    try:
        parse_problem(text, problem.path)
    except HopplanError as exc:
        raise RunFailedError(f"the calibrated problem is not a valid problem file: {exc}") from None
    return text


def write_problem(problem: Problem, cal: Calibration, path: Path) -> None:
    """Write the calibrated problem file to `path`, whole or not at all (hopplan.io.output)."""
    text = problem_text(problem, cal)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _sources(before: str, cal: Calibration) -> str:
    """`sources` with a paragraph that says what the recording changed and what it did not."""
    name = Path(cal.recording).name
    changed = ", ".join(v.name for v in cal.values) or "nothing"
    lines = [before.rstrip("\n").removeprefix("\n"), f"Calibrated by hopplan diagnose from {name}: {changed} "
                                  f"(each value's 95 % interval in its comment)."]
    lines += [f"Reported, not written: {r}." for r in cal.reported]
    if isinstance(cal.servo, str):
        lines.append(f"Servo not fitted: {cal.servo}.")
    return "\n".join(x for x in lines if x) + "\n"


def summary(cal: Calibration, path: Path) -> list[str]:
    """Lines for the diagnosis's report: what was written where, what was reported only."""
    out = [f"calibrated problem {path}:"]
    for v in cal.values:
        shown = ", ".join(f"{_round(x):g}" for x in (v.value if isinstance(v.value, tuple) else (v.value,)))
        spans = ", ".join(f"[{_round(lo):g}, {_round(hi):g}]" for lo, hi in v.ci95)
        out.append(f"  {v.name} = {shown} {v.unit}  (95 % {spans}; {v.source})")
    if not cal.values:
        out.append("  no value changed: the problem file stands")
    out += [f"  reported, not written: {r}" for r in cal.reported]
    if isinstance(cal.servo, str):
        out.append(f"  servo not fitted: {cal.servo}")
    return out
