"""The library of candidate effects: physics the nominal model leaves out.

An effect is ONE object (`Effect`): its name, its parameters (unit, bounds, a typical size),
how it changes a run (a function from a `Scenario` and parameter values to a new `Scenario`),
where its fits start, how the blind study draws it, which recording columns it needs, whether
it is slow enough to be fitted only on demand, and the nuisances it brings into its fits. A
scenario is everything a run adds to the nominal model: `Physics` fields, a changed body
mass, the joint columns' clock offset, a servo that slows down, and the replay's corrections
that every fit estimates (the nuisances). Synthesis (synth.py), the diagnosis (fit.py,
search.py) and the study (study.py) read effects only through these fields, so a new effect
is one `Effect` (in `LIBRARY`, or in a library passed to `diagnose`) plus its physics in the
two simulators.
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
from hopplan.model import HopModel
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
    rate_offset_rad_s: float = 0.0  # nuisance: added to the replayed joint rate where the momenta are taken
    ringing_offset: tuple[float, float] = (0.0, 0.0)  # nuisance: (q6 [rad], q6' [rad/s]) added at separation

    def model(self, model: HopModel) -> HopModel:
        """The model with this scenario's masses."""
        for link, kg in self.masses_kg:
            model = model.with_mass(link, kg)
        return model


@dataclass(frozen=True)
class Param:
    """One parameter of an effect, in SI units (`unit` says which; `meaning` what it is)."""

    name: str
    unit: str
    lo: float
    hi: float
    scale: float  # typical size: the fit's step scale and starting offset
    null: float | None = 0.0  # the value that means "no effect" (None: no finite such value)
    floor_samples: float = 0.0  # below this many sample intervals a time is not resolved
    meaning: str = ""
    # The 95 % half-width, relative to the value, that the model's own error adds to the interval (a
    # bias the residuals cannot show); None: the replayed joint's error every parameter has (fit.MODEL_REL_ERROR).
    model_rel_error: float | None = None

    def check(self, effect: str, value: float) -> None:
        """An InputError unless `value` lies within the bounds."""
        if not self.lo <= value <= self.hi:
            raise InputError(f"--effect {effect}: {self.name} = {value:g} {self.unit} is outside "
                             f"[{self.lo:g}, {self.hi:g}] {self.unit}")


@dataclass(frozen=True)
class Uncertainty:
    """The replay's uncertainty that the nuisances' priors are sized by."""

    joint_rad: float  # the joint's noise
    rate_rad_s: float  # the replayed joint rate at release


@dataclass(frozen=True)
class Nuisance:
    """A variable fitted besides the effects' parameters, held near 0 by a Gaussian prior: one of
    the replay's least certain numbers. Reported with the fit, never as an effect."""

    name: str
    unit: str  # "rad" or "rad/s"
    prior: Callable[[Uncertainty], float]  # the prior's standard deviation [unit]
    change: Callable[[Scenario, float], Scenario]


RINGING_PRIOR = 10.0  # the ringing offsets' priors: this many times the joint's noise and rate prior

# Every fit estimates the joint rate at separation (the encoder's rate is the replay's least certain number).
RATE_OFFSET = Nuisance("rate_offset", "rad/s", lambda u: u.rate_rad_s,
                       lambda s, v: dataclasses.replace(s, rate_offset_rad_s=v))
# With a compliant q6, the ringing's state at separation: its phase hangs on the last
# milliseconds of the joint's release transient, which a smoothed replay rounds off.
RINGING = (
    Nuisance("ringing_q6", "rad", lambda u: RINGING_PRIOR * u.joint_rad,
             lambda s, v: dataclasses.replace(s, ringing_offset=(v, s.ringing_offset[1]))),
    Nuisance("ringing_q6_rate", "rad/s", lambda u: RINGING_PRIOR * u.rate_rad_s,
             lambda s, v: dataclasses.replace(s, ringing_offset=(s.ringing_offset[0], v))),
)


@dataclass(frozen=True)
class OnDemand:
    """A slow effect (an ODE integrated per evaluation) is fitted only where the search of the
    others leaves `channel` out of its noise band, with wider tolerances."""

    channel: str  # a pose channel, e.g. "ab2_theta"
    shows: str  # what the channel is, for the report: "AB2's heading"
    sign: str  # what the effect would show there: "a compliant q6"


Draw = Callable[[np.random.Generator, "Effect"], dict[str, float]]


@dataclass(frozen=True)
class Effect:
    """One candidate effect: its parameters, how it changes a scenario, and how it is fitted and drawn."""

    name: str
    summary: str
    params: tuple[Param, ...]
    change: Callable[[Scenario, dict[str, float]], Scenario]
    start: tuple[float, ...]  # where a fit starts
    draw: Draw  # the study's random values: the effect clearly present (rng, this effect bounded)
    more_starts: tuple[tuple[float, ...], ...] = ()  # further starts where the misfit has several minima
    scan: tuple[tuple[float, ...], ...] = ()  # a grid scanned on the toss's first second for the start
    needs: tuple[str, ...] = ()  # recording columns without which it cannot be told from the nominal model
    #                               ("a|b": either will do)
    needs_why: str = ""  # why, for the report
    on_demand: OnDemand | None = None  # slow: fitted only where a channel asks
    nuisances: tuple[Nuisance, ...] = ()  # brought into every fit that has this effect
    vehicle: str | None = None  # an effect on one vehicle's body (mass_error)
    for_model: Callable[[Effect, HopModel], Effect] | None = None  # bounds that depend on the model
    # Effects that leave what this one leaves: where the search chooses this one beside others, each
    # is fitted in its place (named if better, else an alternative: `search._swapped`); a slow one
    # among them is fitted on demand where the search chooses this one.
    look_alikes: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        """The name, with the vehicle where the effect is on one."""
        return self.name if self.vehicle is None else f"{self.name}({self.vehicle})"

    def bounded(self, model: HopModel) -> Effect:
        """The effect with bounds that depend on the model (a body mass's nominal value)."""
        return self if self.for_model is None else self.for_model(self, model)

    def apply(self, scenario: Scenario, values: dict[str, float]) -> Scenario:
        """`scenario` with this effect at `values` (parameter name -> value)."""
        return self.change(scenario, values)

    def sample(self, rng: np.random.Generator) -> dict[str, float]:
        """Random values for the study (an effect already bounded for its model)."""
        return {k: float(v) for k, v in self.draw(rng, self).items()}


def signed(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A random magnitude in [lo, hi] with a random sign."""
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(lo, hi))


def _physics(scenario: Scenario, **fields: object) -> Scenario:
    return dataclasses.replace(scenario, physics=dataclasses.replace(scenario.physics, **fields))


def _mass_bounds(effect: Effect, model: HopModel) -> Effect:
    m = model.mass[BODY[effect.vehicle]]
    p = dataclasses.replace(effect.params[0], lo=0.5 * m, hi=2.0 * m, scale=0.05 * m, null=m)
    return dataclasses.replace(effect, params=(p,), start=(1.02 * m,))


def _mass(vehicle: str) -> Effect:
    def change(s: Scenario, p: dict[str, float]) -> Scenario:
        return dataclasses.replace(s, masses_kg=(*s.masses_kg, (BODY[vehicle], p["mass_kg"])))

    return Effect("mass_error", f"{vehicle}'s body mass differs from the problem file",
                  (Param("mass_kg", "kg", 0.0, math.inf, 0.5, meaning="the body's true mass"),), change, (1.0,),
                  lambda rng, e: {"mass_kg": e.params[0].null * (1.0 + signed(rng, 0.1, 0.3))},
                  vehicle=vehicle, for_model=_mass_bounds)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


TABLE_TILT = Effect(
    "table_tilt", "a uniform in-plane acceleration on every body (a tilted table)",
    (Param("ax", "m/s^2", -0.05, 0.05, 1e-3, meaning="acceleration along the table's x"),
     Param("ay", "m/s^2", -0.05, 0.05, 1e-3, meaning="acceleration along the table's y")),
    lambda s, p: _physics(s, accel_m_s2=(p["ax"], p["ay"])), (0.0, 0.0),
    lambda rng, e: {"ax": signed(rng, 3e-4, 2e-3), "ay": signed(rng, 3e-4, 2e-3)})
DRAG = Effect(
    "drag", "a linear viscous force F = -c m v on each vehicle",
    (Param("c", "1/s", 0.0, 2.0, 0.02, meaning="drag per unit mass and speed"),),
    lambda s, p: _physics(s, drag_per_s=p["c"]), (0.02,),
    lambda rng, e: {"c": rng.uniform(0.02, 0.1)})
RELEASE_IMPULSE = Effect(
    "release_impulse", "an impulse on AB1 at the grasp at release, the opposite on AB2",
    (Param("jx", "N s", -0.5, 0.5, 0.005, meaning="impulse on AB1 along the table's x"),
     Param("jy", "N s", -0.5, 0.5, 0.005, meaning="impulse on AB1 along the table's y")),
    lambda s, p: _physics(s, release_impulse_n_s=(p["jx"], p["jy"])), (0.0, 0.0),
    lambda rng, e: {"jx": signed(rng, 3e-3, 2e-2), "jy": signed(rng, 3e-3, 2e-2)},
    look_alikes=("release_delay", "coupling_compliance"))
RELEASE_DELAY = Effect(
    "release_delay", "the vehicles separate dt after the recorded release time",
    (Param("dt", "s", 0.0, 0.5, 0.02, floor_samples=0.25, meaning="separation after the release time"),),
    lambda s, p: _physics(s, release_delay_s=p["dt"]), (0.02,),
    lambda rng, e: {"dt": rng.uniform(0.03, 0.15)}, more_starts=((0.1,),),
    look_alikes=("release_impulse", "coupling_compliance"))
# The spring's ringing in the toss is driven by the replayed joint's acceleration, the replay's least
# certain number: the encoder's 0.088 deg steps and the stamps' jitter move the fitted damping by
# about 9 % (RMS; the stiffness by 2 %). Measured on MuJoCo flights of 8 springs (k 5-67 N m/rad,
# c 0.16-0.49 N m s/rad) at 60-118 Hz, stamps jittering 0.1-1 ms, mocap noise 10-40 times below a
# testbed's so that the fit's own spread is small: c -18 % to +9 %, k within 4 %; noise-free with
# q4 exact c within 2 % (docs/diagnosis.md, "Limits"; the replay's parting overlap then 30 ms).
SPRING_DAMPING_REL_ERROR = 0.2
COUPLING_COMPLIANCE = Effect(
    "coupling_compliance", "the passive joint q6 is a torsional spring-damper, not rigid",
    (Param("k", "N m/rad", 2.0, 5000.0, 20.0, null=None, meaning="q6's stiffness"),
     Param("c", "N m s/rad", 0.0, 20.0, 0.2, null=None, meaning="q6's damping",
           model_rel_error=SPRING_DAMPING_REL_ERROR)),
    lambda s, p: _physics(s, q6_spring=(p["k"], p["c"])), (50.0, 0.5),
    lambda rng, e: {"k": _log_uniform(rng, 4.0, 40.0), "c": rng.uniform(0.05, 0.4)},
    # Over a long run the ringing's phase makes the misfit a comb of narrow valleys in k: scan
    # (k, c) with c from a damping-ratio-like factor.
    scan=tuple((float(k), float(z * math.sqrt(k) * 0.1)) for k in np.geomspace(2.0, 3000.0, 40)
               for z in (0.3, 1.0, 3.0)),
    # A well damped spring rings for a fraction of a second after separation, below the heading's
    # noise; what lasts is the momentum split it changed: a kick at the release, or a late one (the
    # look-alikes of those two).
    on_demand=OnDemand("ab2_theta", "AB2's heading", "a compliant q6"),
    nuisances=RINGING)
SERVO_SLOWDOWN = Effect(
    "servo_slowdown", "the joint slows toward the release angle instead of tracking its command",
    (Param("gain", "1/s", 0.2, 50.0, 1.0, null=None,
           meaning="the loop's gain: its rate toward the release angle per radian of error [rad/s per rad]"),
     Param("max_rate", "rad/s", 0.02, 5.0, 0.1, null=None, meaning="the loop's saturated rate")),
    lambda s, p: dataclasses.replace(s, slowdown=Slowdown(p["gain"], p["max_rate"])), (3.0, 0.6),
    lambda rng, e: {"gain": rng.uniform(2.0, 8.0), "max_rate": rng.uniform(0.6, 1.2)},
    more_starts=((1.0, 1.0), (10.0, 0.3)), needs=("q4_cmd",),
    needs_why="the measured q4 is replayed as it is, so a slowing joint is already in the prediction and "
              "cannot be told from its command")
TIME_OFFSET = Effect(
    "time_offset", "the joint columns are late against the motion-capture clock",
    (Param("dt", "s", -0.3, 0.3, 0.01, floor_samples=0.25, meaning="the joint columns' lateness"),),
    lambda s, p: dataclasses.replace(s, joint_delay_s=p["dt"]), (0.0,),
    lambda rng, e: {"dt": signed(rng, 0.03, 0.1)}, more_starts=((0.05,), (-0.05,)), needs=("q4|q4_cmd",),
    needs_why="q4 reconstructed from the poses has the poses' clock")

LIBRARY: tuple[Effect, ...] = (TABLE_TILT, DRAG, RELEASE_IMPULSE, RELEASE_DELAY, _mass("AB1"), _mass("AB2"),
                               COUPLING_COMPLIANCE, SERVO_SLOWDOWN, TIME_OFFSET)
NAMES = tuple(dict.fromkeys(e.name for e in LIBRARY))


def _stiff(rng: np.random.Generator, e: Effect) -> dict[str, float]:
    return {"k": rng.uniform(1000.0, 5000.0), "c": rng.uniform(1.0, 10.0)}


# What any real engine has and the diagnosis must not name: synth can conceal these too.
GRASP_COMPLIANCE = Effect(
    "grasp_compliance", "the grasp q5 is a stiff torsional spring-damper in the toss, not rigid",
    (Param("k", "N m/rad", 2.0, 1e5, 1000.0, null=None, meaning="q5's stiffness"),
     Param("c", "N m s/rad", 0.0, 100.0, 5.0, null=None, meaning="q5's damping")),
    lambda s, p: _physics(s, grasp_spring=(p["k"], p["c"])), (1000.0, 5.0), _stiff)
IMPERFECTIONS: tuple[Effect, ...] = (GRASP_COMPLIANCE,)
# An engine's imperfection as the study draws it: a stiff, not rigid, grasp and q6.
IMPERFECT_ENGINE: tuple[tuple[Effect, Draw], ...] = ((GRASP_COMPLIANCE, _stiff), (COUPLING_COMPLIANCE, _stiff))


def parse(spec: str, model: HopModel,
          library: tuple[Effect, ...] = LIBRARY + IMPERFECTIONS) -> tuple[Effect, dict[str, float]]:
    """'NAME=k:v,k:v' or 'NAME=v,v'; an effect on one vehicle: 'NAME=AB2:v' or 'vehicle:AB2,k:v'."""
    name, _, body = spec.partition("=")
    name = name.strip()
    known = tuple(dict.fromkeys(e.name for e in library))
    if name not in known:
        raise InputError(f"--effect {spec!r}: unknown effect {name!r}; choose one of {', '.join(known)}")
    variants = [e for e in library if e.name == name]
    items = [x.strip() for x in body.split(",") if x.strip()]
    if variants[0].vehicle is not None:
        effect, items = _vehicle_variant(spec, variants, items)
    else:
        effect = variants[0]
    effect = effect.bounded(model)
    return effect, _values(spec, effect, items)


def _vehicle_variant(spec: str, variants: list[Effect], items: list[str]) -> tuple[Effect, list[str]]:
    """The variant for the vehicle that `items` names ('vehicle:AB2' or 'AB2:v'), and the other items."""
    first = variants[0].params[0].name
    vehicles = [e.vehicle for e in variants]
    kv = dict(x.split(":", 1) if ":" in x else (first, x) for x in items)
    vehicle = kv.pop("vehicle", None)
    if vehicle is None:  # 'AB2:10.5'
        vehicle = next((k for k in kv if k in vehicles), None)
        if vehicle is not None:
            kv[first] = kv.pop(vehicle)
    if vehicle not in vehicles:
        raise InputError(f"--effect {spec!r}: {variants[0].name} needs vehicle {' or '.join(vehicles)}, e.g. "
                         f"{variants[0].name}=vehicle:{vehicles[-1]},{first}:VALUE")
    return variants[vehicles.index(vehicle)], [f"{k}:{v}" for k, v in kv.items()]


def _values(spec: str, effect: Effect, items: list[str]) -> dict[str, float]:
    names = [p.name for p in effect.params]
    values: dict[str, float] = {}
    for k, item in enumerate(items):
        key, sep, raw = item.partition(":")
        if not sep:
            key, raw = (names[k] if k < len(names) else "?"), item
        if key not in names:
            raise InputError(f"--effect {spec!r}: {effect.name} has parameters {', '.join(names)}, not {key!r}")
        try:
            values[key] = float(raw)
        except ValueError:
            raise InputError(f"--effect {spec!r}: {key} = {raw!r} is not a number") from None
    missing = [n for n in names if n not in values]
    if missing:
        raise InputError(f"--effect {spec!r}: give {', '.join(missing)} "
                         f"({', '.join(f'{p.name} [{p.unit}]' for p in effect.params)})")
    for p in effect.params:
        p.check(effect.name, values[p.name])
    return values


def scenario_of(effects: list[tuple[Effect, dict[str, float]]]) -> Scenario:
    """The scenario of several effects at their values."""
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
        """Angle [rad], rate [rad/s] and acceleration [rad/s^2] at time t [s] (simulate's Profile)."""
        q, qd = self.values(np.array([t]))
        h = 1e-4
        qdd = (self.values(np.array([t + h]))[1][0] - self.values(np.array([t - h]))[1][0]) / (2 * h)
        return float(q[0]), float(qd[0]), float(qdd)
