"""Fit a hypothesis (a set of effects, none: the nominal model) to a prepared recording.

Least squares (scipy, bounded, scaled variables) over the effects' parameters and the
nuisances (`effects.Nuisance`: the joint rate at separation in every fit, and what the
effects bring, e.g. a q6 spring's ringing state), whose Gaussian priors are residuals too,
and the stack's pose at rest, profiled out of the residuals (`STACK_BOUND`).
The 95 % intervals come from the Jacobian with the misfit's own size and correlation (a
Newey-West sandwich: what a model leaves unexplained is not white noise, and an engine's
misfit is correlated over a fraction of a second), never narrower than the noise alone
makes them, combined with MODEL_REL_ERROR of the effect's size (the replayed joint's own
error, a bias the residuals cannot show; a parameter may say its own, `Param.model_rel_error`:
the spring's damping); a confounded parameter's interval is widened to
its profile likelihood's (`profiled`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import OptimizeResult, least_squares, lsq_linear

from hopplan.diagnose import simulators
from hopplan.diagnose.effects import RATE_OFFSET, Effect, Nuisance, Param, Scenario, SlowdownProfile
from hopplan.diagnose.prepare import JOINT, Prepared
from hopplan.scenario import Physics, Stack, translate

MISFIT_MEMORY_S = 0.5  # the sandwich's window: a model's misfit is taken as correlated up to this long
MODEL_REL_ERROR = 0.03  # what the replayed joint's own error adds, relative to the value (a bias the
#                        residuals cannot show). The own study, where the physics is exact, shows it:
#                        its release delays, time offsets and impulses come out within 1.7, 2.9 and
#                        1.8 % (delays -2 % on average, up to -3.6 %, while the encoder's still
#                        readings were replayed as read: 4 % then)
CORRELATED = 0.95  # |correlation| above which two parameters cannot be told apart
SCAN_WINDOWS_S = (1.0, 2.0, 4.0, 8.0, 16.0)  # from the toss start: a scan sees the first, the fits
#                                              that follow it each next one
# A slow effect's misfit (a ringing ODE's) is smooth only to about its integrator's tolerance: its
# fits take finite differences ten times wider and stop where the cost changes by less than 3e-6
# of itself (a small share of one unit of chi-square, about the integrator's noise).
SLOW_TOLERANCES = {"diff_step": 1e-3, "ftol": 3e-6, "xtol": 1e-6, "x_scale": 1.0}
# A slow fit stops where this many times its mean gain per step so far, over the rest of its budget,
# would not bring its BIC down to where it explains the recording about as well as the nearest fit
# made before it (`_Hopeless`). Measured on every slow fit of 34 MuJoCo study recordings (the
# impulse, delay, spring, time offset, stiction and tilt + spring classes, large and subtle) and both
# benches' nine: a stop would have left a fit on another side of a fit made before than where it
# ended only at factors up to 9.9 (the large stiction 8000's drag + spring + time offset). 100 let a
# look-alike spring that crawls to stiff values at a steady 0.02 % of its misfit a step run most of
# its budget (the bench's tilt + mass + delay: a spring beside the tilt and delay, 56 evaluations of
# 90 at 100 times, 7 at 30).
HOPELESS_PACE = 30.0
PROFILE_LEVEL = 3.84  # chi-square with one degree of freedom at 95 %
PROFILE_BISECTIONS = 5
# The stack where its rest begins is fitted to a rest of a second or so. Its position (AB1's x, y) is
# then off by about the noise / sqrt(rest samples), and that offset stays through the toss and the
# coast: at 1.4 mm of mocap noise it left a tilt with drag unexplained (MuJoCo, held-out subtle seed
# 14201) and a time offset too (13801). Its heading and q5, q6 are off by a few mrad (at q4 = 90 deg
# the chain is straight, and AB2's heading and its position across the chain are all that tell q5
# from q6), and they turn both vehicles' launch: on the MuJoCo bench's nominal 20 s flight (66 Hz,
# 0.5 mm) q5 -1.7 and q6 +2.6 mrad off gave a spurious release impulse a BIC of -452, left 40 s
# nominal flights unexplained and named a tilt with a spurious mass beside it; with them true, the
# impulse's BIC was +4. Every fit refines all five from the whole recording (`STACK_COMPONENTS`: the
# coast tells the launch's direction far better than the rest does): a translation of both
# vehicles' x and y (the model is the same anywhere on the table: a uniform field, drag on the
# velocities) and the three angles linearised about the nominal prediction (`_stack_columns`),
# profiled out of the residuals by least squares (variable projection: the solver has no more
# variables). Each stays within STACK_BOUND times its standard error from the rest segment alone,
# by least squares with bounds: unbounded, a translation of 16 cm took up part of 20 s of a
# 1.8e-3 m/s^2 tilt's drift beside the wrong single, and a three-effect recording (bench_diagnose's)
# was left unexplained. A Gaussian prior of that size does not hold it: the misfit's thousands of
# samples, correlated, outweigh it.
STACK_BOUND = 3.0
STACK_COMPONENTS = ("x_m", "y_m", "theta_rad", "q5_rad", "q6_rad")  # what the correction moves (`Stack`)
STACK_STEP_RAD = 1e-4  # the heading's and q5's, q6's step for their columns (`_stack_columns`)
STACK_RIDGE = 1e-9  # of the normal matrix's trace, added to its diagonal where it is singular


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """A set of effects fitted together (none: the nominal model), with the nuisances they bring."""

    effects: tuple[Effect, ...]

    @property
    def label(self) -> str:
        """The effects' labels joined by ' + ' ('nominal' for none)."""
        return " + ".join(e.label for e in self.effects) or "nominal"

    @property
    def params(self) -> list[tuple[Effect, Param]]:
        """Every effect's parameters, in order (the first part of a fit's variables)."""
        return [(e, p) for e in self.effects for p in e.params]

    @property
    def nuisances(self) -> tuple[Nuisance, ...]:
        """The rate offset, then what the effects bring (once each): the rest of the variables."""
        return tuple(dict.fromkeys((RATE_OFFSET, *(n for e in self.effects for n in e.nuisances))))

    @property
    def slow(self) -> bool:
        """Some effect is slow to evaluate (fitted on demand, with SLOW_TOLERANCES)."""
        return any(e.on_demand is not None for e in self.effects)

    def scenario(self, x: np.ndarray) -> Scenario:
        """The scenario at variables x: the effects' parameters, then the nuisances."""
        s, k = Scenario(), 0
        for e in self.effects:
            n = len(e.params)
            s = e.apply(s, {p.name: float(v) for p, v in zip(e.params, x[k:k + n], strict=True)})
            k += n
        for nuisance, v in zip(self.nuisances, x[k:], strict=True):
            s = nuisance.change(s, float(v))
        return s


def predict(prep: Prepared, scenario: Scenario, t: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Pose channels (and q4 where it is a channel) at recording times t [s] under a scenario, the
    stack as prepared (with the fits' correction of its position: `predicted`)."""
    t = prep.t if t is None else t
    origin = prep.toss_start_s - scenario.joint_delay_s  # toss start on the mocap clock (t0: joint clock)
    slowdown = (SlowdownProfile(scenario.slowdown, prep.release_angle_rad, *prep.command_grid)
                if scenario.slowdown is not None else None)
    profile = prep.replay  # q4 at toss time tau: the joint column at tau + t0
    if slowdown is not None and prep.joint_source == "q4_cmd":
        profile = slowdown
    stack = _at_rest_start(prep, scenario, max(origin - float(prep.t[0]), 0.0))
    out = simulators.poses(prep.model_for(scenario.masses_kg), stack, profile, t - origin,
                           prep.release_time_s - origin, scenario)
    if prep.has_joint_channel:  # q4 from its command: the fitted linear tracker, or the slowed servo's motion
        out[JOINT] = (slowdown.values(t - prep.toss_start_s)[0] if slowdown is not None
                      else np.interp(t, prep.t, prep.tracking))
    return out


def _at_rest_start(prep: Prepared, scenario: Scenario, rest_s: float) -> Stack:
    """The stack still at the recording's first sample, `rest_s` before the toss: the rest segment's
    mean pose less the scenario's field's mean slide over the rest samples (none without a field:
    the mean, the least noisy estimate; with one, unbiased)."""
    physics = Physics.of(prep.problem).plus(scenario.physics)
    tau = prep.rest_t - float(prep.t[0])
    if not tau.size or not np.any(physics.accel_m_s2):
        return dataclasses.replace(prep.stack, rest_s=rest_s)
    slide = np.mean(translate(np.zeros(2), np.zeros(2), tau, physics, "stack")[0], axis=0)
    return dataclasses.replace(prep.stack, x_m=prep.stack.x_m - float(slide[0]), y_m=prep.stack.y_m - float(slide[1]),
                               rest_s=rest_s)


def _stack_columns(prep: Prepared) -> dict[str, np.ndarray]:
    """How each channel moves [m or rad] with the stack correction's components (STACK_COMPONENTS) at
    the recording's times: (samples, 5) per channel. The translation moves a position channel by one
    along its axis; the heading and q5, q6 act through the whole toss and coast, taken from the nominal
    prediction with each changed by STACK_STEP_RAD (linearised: the correction is a few mrad)."""
    if not prep.stack_columns:
        base = predict(prep, Scenario())
        moved = []
        for name in STACK_COMPONENTS[2:]:
            stack = dataclasses.replace(prep.stack, **{name: getattr(prep.stack, name) + STACK_STEP_RAD})
            pred = predict(dataclasses.replace(prep, stack=stack), Scenario())
            moved.append({c: (pred[c] - base[c]) / STACK_STEP_RAD for c in prep.channels})
        for c in prep.channels:
            shift = np.tile([float(c in (f"ab1_{axis}", f"ab2_{axis}")) for axis in ("x", "y")], (prep.t.size, 1))
            prep.stack_columns[c] = np.column_stack([shift, *(m[c] for m in moved)])
    return prep.stack_columns


def _stack_design(prep: Prepared, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The stack correction's columns at the weighted residual's rows for the first n samples
    (each channel's recorded ones) and the upper Cholesky factor of their normal matrix; kept on the
    prepared recording."""
    if n not in prep.stack_terms:
        columns = _stack_columns(prep)
        a = np.vstack([columns[c][:n][np.isfinite(prep.observed[c][:n])] / prep.sigma[c] for c in prep.channels])
        g = a.T @ a
        try:
            u = np.linalg.cholesky(g).T
        except np.linalg.LinAlgError:  # a component the samples leave free (too few rest readings, say)
            u = np.linalg.cholesky(g + STACK_RIDGE * np.trace(g) * np.eye(len(STACK_COMPONENTS))).T
        prep.stack_terms[n] = (a, u)
    return prep.stack_terms[n]


def stack_bound(prep: Prepared) -> np.ndarray:
    """How far the correction may move each of the stack's components (STACK_COMPONENTS [m, m, rad,
    rad, rad]): STACK_BOUND times its standard error from the rest segment alone (the correction's
    columns over the rest samples, the others free)."""
    if "bound" not in prep.stack_terms:
        u = _stack_design(prep, max(prep.rest_t.size, 1))[1]
        prep.stack_terms["bound"] = STACK_BOUND * np.linalg.norm(np.linalg.inv(u), axis=1)
    return prep.stack_terms["bound"]


def _stack_fix(prep: Prepared, r: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The weighted residual r (the first n samples) less the stack correction that fits it best
    within `stack_bound` (least squares with bounds, on the normal equations' Cholesky factor: an
    unbounded fit clipped to the box can be far from the best one in it); and that correction
    (STACK_COMPONENTS)."""
    a, u = _stack_design(prep, n)
    bound = stack_bound(prep)
    d = lsq_linear(u, solve_triangular(u, a.T @ r, trans="T"), bounds=(-bound, bound), method="bvls").x
    return r - a @ d, d


def _weighted(prep: Prepared, pred: dict[str, np.ndarray], n: int) -> np.ndarray:
    """Every channel's recorded samples among the first n, less the prediction, in units of its noise."""
    parts = []
    for c in prep.channels:
        y = prep.observed[c][:n]
        ok = np.isfinite(y)
        parts.append((y[ok] - pred[c][:n][ok]) / prep.sigma[c])
    return np.concatenate(parts)


def stack_correction(prep: Prepared, pred: dict[str, np.ndarray]) -> np.ndarray:
    """The stack correction (STACK_COMPONENTS) that fits the whole recording best under the
    predicted channels `pred`, within `stack_bound`."""
    return _stack_fix(prep, _weighted(prep, pred, prep.t.size), prep.t.size)[1]


def predicted(prep: Prepared, hyp: Hypothesis, x: np.ndarray) -> dict[str, np.ndarray]:
    """The channels at the recording's times as fit variables x give them: the scenario's prediction
    with the stack correction that fits the recording best (`residuals`)."""
    pred = predict(prep, hyp.scenario(x))
    d = stack_correction(prep, pred)
    columns = _stack_columns(prep)
    return {c: pred[c] + columns[c] @ d for c in prep.channels}


def _priors(prep: Prepared, hyp: Hypothesis) -> np.ndarray:
    """Prior standard deviations of the hypothesis's nuisances."""
    return np.array([n.prior(prep.uncertainty) for n in hyp.nuisances])


def residuals(prep: Prepared, hyp: Hypothesis, x: np.ndarray, until_s: float | None = None) -> np.ndarray:
    """Weighted residuals of every channel (up to `until_s` [s] where given) with the stack
    translation that fits them best taken out (within `stack_bound`), then the
    nuisances' priors; x: the hypothesis's parameters, then its nuisances."""
    t = prep.t if until_s is None else prep.t[prep.t <= until_s]
    k = len(hyp.params)
    r = _stack_fix(prep, _weighted(prep, predict(prep, hyp.scenario(x), t), t.size), t.size)[0]
    return np.concatenate([r, x[k:] / _priors(prep, hyp)])


@dataclass(frozen=True)
class Fit:
    """One hypothesis fitted to the recording."""

    label: str
    effects: tuple[str, ...]
    values: dict[str, dict[str, float]]  # effect label -> parameter -> value
    ci95: dict[str, dict[str, tuple[float, float]]]
    units: dict[str, dict[str, str]]
    chi2: float
    n: int
    k: int
    nuisance: dict[str, tuple[float, str]]  # name -> (value, unit)
    warnings: tuple[str, ...]
    x: tuple[float, ...] = field(repr=False)
    confounded: tuple[int, ...] = ()  # effect parameters nearly confounded with another variable
    dispersion: float = 1.0  # the misfit's long-run variance per sample in noise units (1: white noise)
    pose_samples: int | None = None  # of the n, the pose channels' (None: all; the rest are the joint's)
    pose_chi2: float | None = None  # their share of chi2

    @property
    def bic(self) -> float:
        """chi2 + k ln N."""
        return self.chi2 + self.k * math.log(self.n)

    @property
    def poses(self) -> tuple[float, int]:
        """The pose channels' chi2 and samples: what the noise test judges (the joint's tracking apart)."""
        if self.pose_samples is None or self.pose_chi2 is None:
            return self.chi2, self.n
        return self.pose_chi2, self.pose_samples

    def to_json(self) -> dict:
        """The fit for the diagnosis's JSON (nuisances in degrees)."""
        return {"label": self.label, "params": self.values, "ci95": {e: {p: interval(v) for p, v in d.items()}
                                                                       for e, d in self.ci95.items()},
                "units": self.units, "chi2": self.chi2, "n": self.n, "k": self.k, "bic": self.bic,
                **{f"{name}_deg" + ("_s" if unit == "rad/s" else ""): math.degrees(v)
                   for name, (v, unit) in self.nuisance.items()},
                "warnings": list(self.warnings)}


def interval(v: tuple[float, float]) -> list[float] | None:
    """A 95 % interval for JSON; None where the parameter is not determined."""
    return list(v) if all(math.isfinite(x) for x in v) else None


Bar = tuple[float, float]  # a fit made before: its BIC, and the BIC up to which another explains about as well
# Where a fit's finite differences are evaluated: (hypothesis, variables (unscaled) of each point) -> the
# residuals at each (the fit workers', for a fit made alone while they would idle).
Columns = Callable[["Hypothesis", list[np.ndarray]], list[np.ndarray]]
MapLike = Callable[[Callable, Iterable[np.ndarray]], list[np.ndarray]]  # scipy's `workers`


def fit(prep: Prepared, hyp: Hypothesis, start: np.ndarray | None = None, bars: Sequence[Bar] = (),
        columns: Columns | None = None) -> Fit:
    """Least squares over the hypothesis's parameters and its nuisances (scaled variables), from
    the effects' own starts, or from `start` (parameters: where the fit of the hypothesis less its
    last effect ended, that effect at its own start; a step of the forward search) and the last
    effect's further starts (that fit tried the others' already); a slow hypothesis only from
    `start` where given, and stopped where it cannot reach the nearest of `bars` (the fits made
    before) below it (`_Hopeless`). With `columns`, the finite differences' points are evaluated
    there (the same numbers: the same residuals at the same points)."""
    scale, lo, hi = _layout(prep, hyp)

    def fun(z: np.ndarray) -> np.ndarray:
        return residuals(prep, hyp, z * scale)

    spread: MapLike = map if columns is None else (lambda _, zs: columns(hyp, [z * scale for z in zs]))
    best = _solve(prep, hyp, fun, scale, lo, hi, start, tuple(bars), spread)
    return _summary(hyp, best, scale, _memory(prep), _pose_samples(prep))


def _pose_samples(prep: Prepared) -> int:
    """How many of the weighted residual's rows are the pose channels' (they come first: `_weighted`)."""
    return sum(int(np.isfinite(prep.observed[c]).sum()) for c in prep.channels if c != JOINT)


def _memory(prep: Prepared) -> int:
    """The sandwich's window in samples (MISFIT_MEMORY_S at the recording's median rate)."""
    return max(1, round(MISFIT_MEMORY_S / float(np.median(np.diff(prep.t)))))


def _solve(prep: Prepared, hyp: Hypothesis, fun: Callable[[np.ndarray], np.ndarray], scale: np.ndarray,
           lo: np.ndarray, hi: np.ndarray, start: np.ndarray | None, bars: tuple[Bar, ...],
           spread: MapLike) -> OptimizeResult:
    """The best of the least-squares runs from each start (scaled variables; the finite differences'
    points evaluated by `spread`)."""
    n_nuisance = len(hyp.nuisances)
    if start is None:
        starts = starts_of(prep, hyp)
    else:
        starts = [start] if hyp.slow else [start, *starts_of(prep, hyp, len(hyp.effects) - 1)]
    # A slow fit first frees all the rest with the slow effects' parameters held: those evaluations reuse the toss.
    held = np.array([e.on_demand is not None for e, _ in hyp.params] + [False] * n_nuisance)
    best = None
    for s in starts:
        z0 = np.clip(np.append(s, np.zeros(n_nuisance)) / scale, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
        budget = (10 if hyp.slow else 40) * (len(z0) + 1)
        if hyp.slow:  # the held fit's budget is least_squares's own (100 per variable)
            z0 = _refit(fun, z0, ~held, lo, hi, spread, **SLOW_TOLERANCES,
                        callback=_Hopeless(bars, hyp, 100 * int(np.sum(~held)))).x
        sol = least_squares(fun, z0, bounds=(lo, hi), max_nfev=budget, workers=spread,
                            **({**SLOW_TOLERANCES, "callback": _Hopeless(bars, hyp, budget)} if hyp.slow
                               else {"diff_step": 1e-4, "x_scale": 1.0}))
        if best is None or sol.cost < best.cost:
            best = sol
    return best


class _Hopeless:
    """A slow fit's callback: it stops the fit (StopIteration) where, at HOPELESS_PACE times its
    mean gain per step so far, the rest of its budget could not bring its BIC down to where it
    explains the recording about as well as the nearest fit of `bars` below it (a fit within that
    of one runs on). Such a fit could change no comparison (which fit is best, which lowers BIC
    alone, which explains the recording about as well): its misfit is reported where it stopped,
    within a hundredth of that gap of where it would have ended. A spring fitted to a recording
    without one (a look-alike's, or physics outside the library) wanders to stiff values and
    crawls there for seconds a fit."""

    def __init__(self, bars: tuple[Bar, ...], hyp: Hypothesis, budget: int) -> None:
        self.bars, self.budget, self.n_nuisance = bars, budget, len(hyp.nuisances)
        self.k = len(hyp.params) + self.n_nuisance - 1  # as Fit.k
        self.first: float | None = None
        self.steps = 0

    def __call__(self, intermediate_result: OptimizeResult) -> None:
        r = intermediate_result.fun[:-self.n_nuisance]
        bic = float(np.sum(r ** 2)) + self.k * math.log(r.size)
        self.steps += 1
        if self.first is None:
            self.first = bic
            return
        if any(lo < bic <= hi for lo, hi in self.bars):
            return
        below = [hi for _, hi in self.bars if hi < bic]
        pace = max(self.first - bic, 0.0) / (self.steps - 1)
        if below and bic - max(below) > HOPELESS_PACE * pace * (self.budget - intermediate_result.nfev):
            raise StopIteration


def _summary(hyp: Hypothesis, best: OptimizeResult, scale: np.ndarray, lags: int, pose_samples: int) -> Fit:
    """The fit's values, 95 % intervals, BIC terms and warnings from the solver's result (the residual's
    first `pose_samples` rows are the pose channels')."""
    k, n_nuisance = len(hyp.params), len(hyp.nuisances)
    x, r = best.x * scale, best.fun
    chi2 = float(np.sum(r[:-n_nuisance] ** 2))
    n = r.size - n_nuisance
    k_bic = k + n_nuisance - 1  # every model fits the rate; the others count
    cov, dispersion = _covariance(best.jac, r, n, lags, scale)
    values: dict[str, dict[str, float]] = {}
    ci: dict[str, dict[str, tuple[float, float]]] = {}
    units: dict[str, dict[str, str]] = {}
    warnings: list[str] = []
    size = _sizes(hyp, x)
    for i, (e, p) in enumerate(hyp.params):
        stat = 1.96 * math.sqrt(max(cov[i, i], 0.0)) if cov is not None else math.inf
        half = math.hypot(stat, (MODEL_REL_ERROR if p.model_rel_error is None else p.model_rel_error) * size[i])
        values.setdefault(e.label, {})[p.name] = float(x[i])
        ci.setdefault(e.label, {})[p.name] = (float(x[i] - half), float(x[i] + half))
        units.setdefault(e.label, {})[p.name] = p.unit
        if np.isclose(x[i], p.lo, atol=1e-6 * p.scale) or np.isclose(x[i], p.hi, atol=1e-6 * p.scale):
            warnings.append(f"{e.label}: {p.name} ended at its bound {x[i]:.4g} {p.unit}")
    names = [f"{e.label}.{p.name}" for e, p in hyp.params] + [nu.name for nu in hyp.nuisances]
    confounded = _confounded(hyp, cov, names, k, warnings)
    nuisance = {nu.name: (float(v), nu.unit) for nu, v in zip(hyp.nuisances, x[k:], strict=True)}
    return Fit(hyp.label, tuple(e.label for e in hyp.effects), values, ci, units, chi2, n, k_bic, nuisance,
               tuple(warnings), tuple(float(v) for v in x), confounded, dispersion, pose_samples,
               float(np.sum(r[:pose_samples] ** 2)))


def _sizes(hyp: Hypothesis, x: np.ndarray) -> list[float]:
    """Each parameter's effect size for the model error: its distance from "no effect", or for a
    vector (an effect's parameters in one unit: a tilt's ax, ay) the vector's magnitude."""
    out = []
    for e, p in hyp.params:
        same = [i for i, (f, q) in enumerate(hyp.params) if f is e and q.unit == p.unit]
        out.append(math.sqrt(sum((x[i] - (hyp.params[i][1].null or 0.0)) ** 2 for i in same)))
    return out


def _confounded(hyp: Hypothesis, cov: np.ndarray | None, names: list[str], k: int,
                warnings: list[str]) -> tuple[int, ...]:
    """The effect parameters (indices below k) correlated beyond CORRELATED with another variable;
    a warning for each such pair."""
    if cov is None:
        warnings.append(f"{hyp.label}: the parameters cannot be told apart (singular Jacobian)")
        return ()
    confounded: set[int] = set()
    d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
    corr = cov / np.outer(d, d)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            if abs(corr[i, j]) > CORRELATED:
                warnings.append(f"{names[i]} and {names[j]} cannot be told apart "
                                f"(correlation {corr[i, j]:+.3f})")
                confounded |= {m for m in (i, j) if m < k}
    return tuple(sorted(confounded))


def starts_of(prep: Prepared, hyp: Hypothesis, fitted: int = 0) -> list[np.ndarray]:
    """Starting points of the parameters: each effect's own (a scan's best where it has a scan),
    and its further starts where its misfit has several minima; with `fitted`, only the further
    starts of the effects after the first `fitted` (whose starts a fit without the rest tried)."""
    base = np.array([s for e in hyp.effects for s in e.start], dtype=float)
    k = 0
    for e in hyp.effects:
        if e.scan:
            if e.label not in prep.scans:
                prep.scans[e.label] = scan_start(prep, e)
            base[k:k + len(e.params)] = prep.scans[e.label]
        k += len(e.params)
    starts = [base] if not fitted else []
    k = 0
    for i, e in enumerate(hyp.effects):
        for extra in e.more_starts if i >= fitted else ():
            s = base.copy()
            s[k:k + len(extra)] = extra
            starts.append(s)
        k += len(e.params)
    return starts


def scan_start(prep: Prepared, effect: Effect, costs: Sequence[float] | None = None) -> tuple[float, ...]:
    """Where to start the fit of an effect whose misfit has many narrow minima (a q6 spring: over
    a long run the ringing's phase makes it a comb of valleys in k, one per period gained): the
    best of its scan grid on the toss's first second, where the valleys are wide (`costs`: the
    grid's `scan_costs`, where they are known), then its first parameter followed while the window
    doubles, up to the release, the others held at the grid's (the toss hardly sees a stiff
    spring's damping: followed too, it drifted to where AB2's light L3 rings on after the release
    for the whole coast, each evaluation of the fits that start there several times dearer)."""
    hyp = Hypothesis((effect,))
    scale, lo, hi = _layout(prep, hyp)
    n = len(effect.params)
    nuisances = np.zeros(len(scale) - n)

    def cost(v: np.ndarray, until: float) -> np.ndarray:
        return residuals(prep, hyp, np.append(v, nuisances), until)

    costs = scan_costs(prep, effect, range(len(effect.scan))) if costs is None else costs
    z = np.array(effect.scan[int(np.argmin(costs))]) / scale[:n]
    for window in SCAN_WINDOWS_S[1:]:  # up to the release: the coast needs the nuisances
        until = min(prep.toss_start_s + window, prep.release_time_s)
        z = _refit(lambda zz, until=until: cost(zz * scale[:n], until), z, np.arange(n) < 1, lo[:n], hi[:n],
                   diff_step=1e-4, max_nfev=20).x
        if until >= prep.release_time_s:
            break
    return tuple(float(v) for v in z * scale[:n])


def scan_costs(prep: Prepared, effect: Effect, points: Sequence[int]) -> list[float]:
    """The misfit (chi-square) at these points of the effect's scan grid (indices) on the toss's
    first SCAN_WINDOWS_S[0], its nuisances at zero."""
    hyp = Hypothesis((effect,))
    nuisances = np.zeros(len(hyp.nuisances))
    until = prep.toss_start_s + SCAN_WINDOWS_S[0]
    return [float(np.sum(residuals(prep, hyp, np.append(effect.scan[i], nuisances), until) ** 2)) for i in points]


def _layout(prep: Prepared, hyp: Hypothesis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale, lower and upper bounds (in scales) of a fit's variables: parameters, then nuisances."""
    specs = [p for _, p in hyp.params]
    priors = _priors(prep, hyp)
    scale = np.array([p.scale for p in specs] + list(priors))
    lo = np.array([p.lo for p in specs] + list(-20 * priors)) / scale
    hi = np.array([p.hi for p in specs] + list(20 * priors)) / scale
    return scale, lo, hi


Ends = Callable[["Hypothesis", "Fit", list[tuple[int, float]]], list[float]]  # (i, side) -> profile ends


def profiled(prep: Prepared, hyp: Hypothesis, f: Fit, ends: Ends | None = None) -> Fit:
    """A confounded parameter's linear interval can be far too narrow where the misfit is not
    quadratic: widen it to the profile-likelihood interval (the parameter held at a value, all
    the rest refitted, out to where the objective has risen by PROFILE_LEVEL times the misfit's
    dispersion). Each end is its own search (`profile_end`): `ends` computes them (default: one
    after the other here; the workers split them)."""
    if not f.confounded:
        return f
    jobs = [(i, sign) for i in f.confounded for sign in (-1.0, 1.0)]
    found = ends(hyp, f, jobs) if ends is not None else [profile_end(prep, hyp, f, i, sign) for i, sign in jobs]
    ci = {e: dict(v) for e, v in f.ci95.items()}
    for i in f.confounded:
        e, p = hyp.params[i]
        a_lo, a_hi = ci[e.label][p.name]
        lo_end, hi_end = (end for (j, _), end in zip(jobs, found, strict=True) if j == i)
        ci[e.label][p.name] = (float(min(a_lo, lo_end)), float(max(a_hi, hi_end)))
    return dataclasses.replace(f, ci95=ci)


def profile_end(prep: Prepared, hyp: Hypothesis, f: Fit, i: int, sign: float) -> float:
    """Where variable i's profile objective reaches the profile level, on the side `sign` (its
    value, unscaled)."""
    scale, lo, hi = _layout(prep, hyp)
    z_best = np.array(f.x) / scale
    s2 = max(f.dispersion, 1.0)
    level = float(np.sum(residuals(prep, hyp, z_best * scale) ** 2)) + PROFILE_LEVEL * s2

    def objective(i: int, zi: float) -> float:
        z = z_best.copy()
        z[i] = zi
        return 2.0 * _refit(lambda zz: residuals(prep, hyp, zz * scale), z, np.arange(z.size) != i, lo, hi,
                            diff_step=1e-4).cost

    e, p = hyp.params[i]
    linear = f.ci95[e.label][p.name][0 if sign < 0 else 1]
    return _profile_end(objective, i, sign, z_best[i], linear / scale[i], lo[i] if sign < 0 else hi[i], level) \
        * scale[i]


def _profile_end(objective: Callable[[int, float], float], i: int, sign: float, best: float, linear: float,
                 bound: float, level: float) -> float:
    """Where variable i's profile objective reaches `level` from its best value toward `bound`
    (on the side `sign`, scaled): bracketed by doubling steps from the linear interval's end, then bisected."""
    inside, step = best, max(abs(linear - best), 1e-6)
    outside = best + sign * step
    while sign * (bound - outside) > 0 and objective(i, outside) < level:  # expand to bracket
        inside, outside, step = outside, outside + sign * 2 * step, 2 * step
    outside = bound if sign * (outside - bound) > 0 else outside
    for _ in range(PROFILE_BISECTIONS):
        mid = 0.5 * (inside + outside)
        inside, outside = (mid, outside) if objective(i, mid) < level else (inside, mid)
    return outside


def _refit(fun: Callable[[np.ndarray], np.ndarray], z: np.ndarray, free: np.ndarray, lo: np.ndarray,
           hi: np.ndarray, spread: MapLike = map, **opts: object) -> OptimizeResult:
    """Least squares over the variables `free` (a mask) only, the others held at z; the result's
    x is the whole vector (the finite differences' points, whole, evaluated by `spread`)."""

    def whole_of(zf: np.ndarray) -> np.ndarray:
        zz = z.copy()
        zz[free] = zf
        return zz

    def sub(zf: np.ndarray) -> np.ndarray:
        return fun(whole_of(zf))

    sol = least_squares(sub, z[free], bounds=(lo[free], hi[free]),
                        workers=lambda _, zfs: spread(fun, [whole_of(zf) for zf in zfs]), **opts)
    whole = z.copy()
    whole[free] = sol.x
    sol.x = whole
    return sol


def _covariance(jac: np.ndarray, r: np.ndarray, n: int, lags: int,
                scale: np.ndarray) -> tuple[np.ndarray | None, float]:
    """Parameter covariance from the Jacobian (scaled variables) and the misfit's dispersion.

    The classical (J^T J)^-1 holds where the residuals r are the measured noise alone. What a model
    leaves unexplained is larger and correlated in time, so each variance is widened to the
    Newey-West sandwich's, B (sum over lags up to `lags` of Bartlett-weighted g_i g_(i+l)^T, g_i = J_i
    r_i, over the n data rows; the priors' rows at lag 0) B, B = (J^T J)^-1, where that is wider; the
    correlations stay the classical ones. The dispersion is the residuals' long-run variance per
    sample (1 for white noise of the measured size)."""
    jtj = jac.T @ jac
    try:
        cov_z = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return None, 1.0
    g = jac * r[:, None]
    meat = g.T @ g
    data, rd = g[:n], r[:n]
    long_run = float(rd @ rd)
    for lag in range(1, min(lags, n - 1) + 1):
        w = 1.0 - lag / (lags + 1.0)
        c = data[:-lag].T @ data[lag:]
        meat += w * (c + c.T)
        long_run += 2.0 * w * float(rd[:-lag] @ rd[lag:])
    dispersion = max(long_run / max(n, 1), 0.0)
    if not np.all(np.isfinite(cov_z)) or np.linalg.cond(jtj) > 1e14:
        return None, dispersion
    widen = np.sqrt(np.maximum(np.diag(cov_z @ meat @ cov_z) / np.maximum(np.diag(cov_z), 1e-300), 1.0))
    return cov_z * np.outer(scale * widen, scale * widen), dispersion
