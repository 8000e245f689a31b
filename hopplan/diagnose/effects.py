"""The library of candidate effects: physics the nominal model leaves out.

Each effect is one small object: a name, its parameters (unit, bounds, a typical
size) and how it changes the simulation, as a function from a `Scenario` and
parameter values to a new `Scenario`. A scenario is everything a run adds to the
nominal model: simulate.Physics fields, a changed body mass, the joint columns'
clock offset, a servo that slows down. Synthesis (synth.py) and diagnosis
(diagnose.py) both read scenarios, so adding an effect is adding one `Effect`
to `LIBRARY`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hopplan.errors import InputError
from hopplan.model import BODY_LINK as BODY
from hopplan.problem import Problem
from hopplan.scenario import Physics


@dataclass(frozen=True)
class Slowdown:
    """servo_slowdown: a saturated position loop aiming at the release angle.

    The joint follows its command until the loop's rate w = max_rate * tanh(gain * (release - q)
    / max_rate) falls below the command's; from then on it slows exponentially, at `gain`,
    toward the release angle (before and after release).
    """

    gain_per_s: float
    max_rate_rad_s: float


@dataclass(frozen=True)
class Scenario:
    """What a run adds to the nominal model; the defaults are the nominal model."""

    physics: Physics = field(default_factory=Physics)
    masses_kg: tuple[tuple[str, float], ...] = ()  # (link, mass) overrides
    joint_delay_s: float = 0.0  # the joint columns are this late against the mocap clock
    slowdown: Slowdown | None = None

    def problem(self, problem: Problem) -> Problem:
        """The problem with this scenario's masses."""
        for link, kg in self.masses_kg:
            problem = problem.with_mass(link, kg)
        return problem


@dataclass(frozen=True)
class Param:
    name: str
    unit: str
    lo: float
    hi: float
    scale: float  # typical size: the fit's step scale and starting offset
    null: float | None = 0.0  # the value that means "no effect" (None: no finite such value)
    floor_samples: float = 0.0  # below this many sample intervals a time is not resolved

    def check(self, effect: str, value: float) -> None:
        if not self.lo <= value <= self.hi:
            raise InputError(f"--effect {effect}: {self.name} = {value:g} {self.unit} is outside "
                             f"[{self.lo:g}, {self.hi:g}] {self.unit}")


@dataclass(frozen=True)
class Effect:
    """One candidate effect: its parameters and how it changes a scenario."""

    name: str
    summary: str
    params: tuple[Param, ...]
    change: Callable[[Scenario, dict[str, float]], Scenario]
    start: tuple[float, ...]  # where a fit starts
    vehicle: str | None = None  # mass_error: which vehicle's body

    @property
    def label(self) -> str:
        return self.name if self.vehicle is None else f"{self.name}({self.vehicle})"

    def bounded(self, problem: Problem) -> Effect:
        """The effect with bounds that depend on the problem (a body mass's nominal value)."""
        if self.vehicle is None:
            return self
        m = getattr(problem.links, BODY[self.vehicle]).mass_kg
        p = dataclasses.replace(self.params[0], lo=0.5 * m, hi=2.0 * m, scale=0.05 * m, null=m)
        return dataclasses.replace(self, params=(p,), start=(1.02 * m,))

    def apply(self, scenario: Scenario, values: dict[str, float]) -> Scenario:
        return self.change(scenario, values)


def _physics(scenario: Scenario, **fields: object) -> Scenario:
    return dataclasses.replace(scenario, physics=dataclasses.replace(scenario.physics, **fields))


def _mass(vehicle: str) -> Effect:
    def change(s: Scenario, p: dict[str, float]) -> Scenario:
        return dataclasses.replace(s, masses_kg=(*s.masses_kg, (BODY[vehicle], p["mass_kg"])))

    return Effect("mass_error", f"{vehicle}'s body mass differs from the problem file",
                  (Param("mass_kg", "kg", 0.0, math.inf, 0.5),), change, (1.0,), vehicle)


LIBRARY: tuple[Effect, ...] = (
    Effect("table_tilt", "a uniform in-plane acceleration on every body (a tilted table)",
           (Param("ax", "m/s^2", -0.05, 0.05, 1e-3), Param("ay", "m/s^2", -0.05, 0.05, 1e-3)),
           lambda s, p: _physics(s, accel_m_s2=(p["ax"], p["ay"])), (0.0, 0.0)),
    Effect("drag", "a linear viscous force F = -c m v on each vehicle",
           (Param("c", "1/s", 0.0, 2.0, 0.02),),
           lambda s, p: _physics(s, drag_per_s=p["c"]), (0.02,)),
    Effect("release_impulse", "an impulse on AB1 at the grasp at release, the opposite on AB2",
           (Param("jx", "N s", -0.5, 0.5, 0.005), Param("jy", "N s", -0.5, 0.5, 0.005)),
           lambda s, p: _physics(s, release_impulse_n_s=(p["jx"], p["jy"])), (0.0, 0.0)),
    Effect("release_delay", "the vehicles separate dt after the recorded release time",
           (Param("dt", "s", 0.0, 0.5, 0.02, floor_samples=0.25),),
           lambda s, p: _physics(s, release_delay_s=p["dt"]), (0.02,)),
    _mass("AB1"),
    _mass("AB2"),
    Effect("coupling_compliance", "the passive joint q6 is a torsional spring-damper, not rigid",
           (Param("k", "N m/rad", 2.0, 5000.0, 20.0, null=None), Param("c", "N m s/rad", 0.0, 20.0, 0.2, null=None)),
           lambda s, p: _physics(s, q6_spring=(p["k"], p["c"])), (50.0, 0.5)),
    Effect("servo_slowdown", "the joint slows toward the release angle instead of tracking its command",
           (Param("gain", "1/s", 0.2, 50.0, 1.0, null=None), Param("max_rate", "rad/s", 0.02, 5.0, 0.1, null=None)),
           lambda s, p: dataclasses.replace(s, slowdown=Slowdown(p["gain"], p["max_rate"])), (3.0, 0.6)),
    Effect("time_offset", "the joint columns are late against the motion-capture clock",
           (Param("dt", "s", -0.3, 0.3, 0.01, floor_samples=0.25),),
           lambda s, p: dataclasses.replace(s, joint_delay_s=p["dt"]), (0.0,)),
)
NAMES = tuple(dict.fromkeys(e.name for e in LIBRARY))

# What any real engine has and the diagnosis must not name: synth can conceal these too.
IMPERFECTIONS: tuple[Effect, ...] = (
    Effect("grasp_compliance", "the grasp q5 is a stiff torsional spring-damper in the toss, not rigid",
           (Param("k", "N m/rad", 2.0, 1e5, 1000.0, null=None), Param("c", "N m s/rad", 0.0, 100.0, 5.0, null=None)),
           lambda s, p: _physics(s, grasp_spring=(p["k"], p["c"])), (1000.0, 5.0)),
)


def parse(spec: str, problem: Problem) -> tuple[Effect, dict[str, float]]:
    """'NAME=k:v,k:v' or 'NAME=v,v' (mass_error: 'mass_error=AB2:10.5' or 'vehicle:AB2,mass_kg:10.5')."""
    name, _, body = spec.partition("=")
    name = name.strip()
    known = NAMES + tuple(e.name for e in IMPERFECTIONS)
    if name not in known:
        raise InputError(f"--effect {spec!r}: unknown effect {name!r}; choose one of {', '.join(known)}")
    items = [x.strip() for x in body.split(",") if x.strip()]
    if name == "mass_error":
        kv = dict(x.split(":", 1) if ":" in x else ("mass_kg", x) for x in items)
        vehicle = kv.pop("vehicle", None)
        if vehicle is None:  # 'AB2:10.5'
            vehicle = next((k for k in kv if k in BODY), None)
            if vehicle is not None:
                kv["mass_kg"] = kv.pop(vehicle)
        if vehicle not in BODY:
            raise InputError(f"--effect {spec!r}: mass_error needs vehicle AB1 or AB2, e.g. "
                             f"mass_error=vehicle:AB2,mass_kg:10.5")
        items = [f"{k}:{v}" for k, v in kv.items()]
        effect = next(e for e in LIBRARY if e.vehicle == vehicle).bounded(problem)
    else:
        effect = next(e for e in LIBRARY + IMPERFECTIONS if e.name == name)
    names = [p.name for p in effect.params]
    values: dict[str, float] = {}
    for k, item in enumerate(items):
        key, sep, raw = item.partition(":")
        if not sep:
            key, raw = (names[k] if k < len(names) else "?"), item
        if key not in names:
            raise InputError(f"--effect {spec!r}: {name} has parameters {', '.join(names)}, not {key!r}")
        try:
            values[key] = float(raw)
        except ValueError:
            raise InputError(f"--effect {spec!r}: {key} = {raw!r} is not a number") from None
    missing = [n for n in names if n not in values]
    if missing:
        raise InputError(f"--effect {spec!r}: give {', '.join(missing)} "
                         f"({', '.join(f'{p.name} [{p.unit}]' for p in effect.params)})")
    for p in effect.params:
        p.check(name, values[p.name])
    return effect, values


def scenario_of(effects: list[tuple[Effect, dict[str, float]]]) -> Scenario:
    s = Scenario()
    for effect, values in effects:
        s = effect.apply(s, values)
    return s


def _approach(e0: float, tau: np.ndarray, gain: float, rate: float) -> np.ndarray:
    """Error e(tau) of e' = -rate tanh(gain e / rate) from e0 (closed form, overflow-safe):
    sinh(gain e / rate) = sinh(gain e0 / rate) exp(-gain tau)."""
    u = gain * abs(e0) / rate
    if u == 0.0:
        return np.zeros_like(tau)
    la = u + math.log(-math.expm1(-2.0 * u) / 2.0) - gain * tau  # log sinh(u) - gain tau
    small = la < -20.0
    big = np.where(small, 0.0, la)
    asinh = np.where(small, np.exp(np.minimum(la, 0.0)), big + np.log1p(np.sqrt(1.0 + np.exp(-2.0 * big))))
    return math.copysign(1.0, e0) * rate / gain * asinh


@dataclass(frozen=True, eq=False)
class SlowdownProfile:
    """The joint motion of a Slowdown servo (a Profile for simulate; vectorised `values`).

    The joint tracks its command (t, q, qd samples on the toss clock) until the loop's rate
    toward the release angle, max_rate tanh(gain e / max_rate), falls below the command's
    rate; from then on the loop has it (closed form), so the rate stays continuous.
    """

    slow: Slowdown
    release_rad: float
    command_t: np.ndarray
    command_q: np.ndarray
    command_qd: np.ndarray

    @functools.cached_property
    def engage(self) -> tuple[float, float]:
        """(time [s], error [rad]) at which the loop takes over from the command."""
        g, w = self.slow.gain_per_s, self.slow.max_rate_rad_s
        e = self.release_rad - self.command_q
        cap = w * np.tanh(g * e / w)
        k = np.flatnonzero((np.abs(cap) <= np.abs(self.command_qd)) & (self.command_t > 0))
        k0 = int(k[0]) if k.size else len(e) - 1
        return float(self.command_t[k0]), float(e[k0])

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angle [rad] and rate [rad/s] at times t [s] (t = 0: toss start)."""
        t = np.asarray(t, dtype=float)
        g, w = self.slow.gain_per_s, self.slow.max_rate_rad_s
        t_e, e_e = self.engage
        q = np.interp(t, self.command_t, self.command_q)
        qd = np.interp(t, self.command_t, self.command_qd)
        late = t >= t_e
        if np.any(late):
            e = _approach(e_e, t[late] - t_e, g, w)
            q[late], qd[late] = self.release_rad - e, w * np.tanh(g * e / w)
        return q, qd

    def at(self, t: float) -> tuple[float, float, float]:
        q, qd = self.values(np.array([t]))
        h = 1e-4
        qdd = (self.values(np.array([t + h]))[1][0] - self.values(np.array([t - h]))[1][0]) / (2 * h)
        return float(q[0]), float(qd[0]), float(qdd)
