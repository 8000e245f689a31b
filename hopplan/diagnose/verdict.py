"""The verdict: whether a model explains the recording within its noise, and where and how it
misses when it does not.

**Noise test.** Per channel, the reduced chi-square R = chi2 / n of the model's residual in units
of the channel's band unit (`locate.band_sigma`: a pose's noise with the model's own accuracy,
`locate.MODEL_RMS`, in quadrature; for the joint q4 a tolerance of at least one encoder step).
The noise is measured on the rest segment, about a quadratic, so its
variance has nu = (finite samples before the toss) - 3 degrees of freedom; where the residual is
that noise alone, R follows the F distribution F(n, nu) (for q4's fixed tolerance, chi2(n) / n).
A channel is consistent with its noise where R is below the F quantile at ALPHA / (number of
channels) (Bonferroni: a false alarm in at most ALPHA of recordings). A model explains the
recording within its noise where every channel is consistent and no window mean leaves the noise
band (`locate`: a short, local misfit that the whole-recording chi-square dilutes). Where the model
does not predict the joint (no slowing servo), q4 is its command through the fitted tracker whatever
the hop does: its test is the servo's own, apart (`noise_test`), said beside the verdict, not judged.

**Verdicts** (`Verdict.kind`):
- "nominal": nothing named, and the nominal model passes the test;
- "named": the named effects' model passes the test;
- "unexplained": the nominal model fails it, and no candidate that passes it is named. An effect
  that the search would name but that leaves the recording outside its noise is not named (it
  would be force-fitted): it is reported as the best candidate with the share of the misfit it
  explains. The verdict says where (phases, window, bodies), which channels, the residual's
  shape there (offset, step, growing drift, oscillation) and the best candidates by BIC.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hopplan.diagnose.fit import Fit, interval
from hopplan.diagnose.locate import PHASES, Mismatch, band, band_sigma, locate, phase_of
from hopplan.diagnose.prepare import JOINT, Prepared

ALPHA = 1e-3  # a consistent recording fails the noise test in at most this share of cases
SHAPE_EXPLAINS = 0.9  # a residual's shape is the simplest form that explains this share of it
OSCILLATION_CYCLES = 1.5  # an oscillation shows at least this many periods in its window
CANDIDATES = 3  # the verdict lists this many best candidates
BODIES = {"ab1": "AB1", "ab2": "AB2", JOINT: "the joint q4"}
Columns = dict[str, np.ndarray]  # a model's predicted channels


def body_of(channel: str) -> str:
    """The body (or the joint) a channel measures."""
    return BODIES[channel.split("_")[0]]


@dataclass(frozen=True)
class ChannelTest:
    """One channel's reduced chi-square against its noise, and the limit it must stay below."""

    channel: str
    n: int
    noise_dof: float  # the noise estimate's degrees of freedom (inf: a fixed tolerance)
    chi2: float
    limit: float  # the F (or chi2 / n) quantile at ALPHA / channels
    apart: bool = False  # the servo's own test (q4 against its fitted tracker), not the hop's (`noise_test`)

    @property
    def reduced(self) -> float:
        return self.chi2 / max(self.n, 1)

    @property
    def consistent(self) -> bool:
        return self.reduced <= self.limit

    @property
    def excess(self) -> float:
        """chi2 beyond what the noise gives (n), never below 0."""
        return max(self.chi2 - self.n, 0.0)

    def to_json(self) -> dict:
        return {"reduced_chi2": self.reduced, "limit": self.limit, "n": self.n,
                "noise_dof": None if math.isinf(self.noise_dof) else self.noise_dof, "consistent": self.consistent,
                "apart": self.apart}


@dataclass(frozen=True)
class NoiseTest:
    """A model's residual against the noise: each channel's test and the band's located mismatch."""

    channels: tuple[ChannelTest, ...]  # every channel's, the servo's (apart) among them
    mismatch: Mismatch  # located on the judged channels

    @property
    def judged(self) -> tuple[ChannelTest, ...]:
        """The tests the model is judged by: every channel's but the servo's (apart)."""
        return tuple(c for c in self.channels if not c.apart)

    @property
    def servo(self) -> ChannelTest | None:
        """The servo's own test, where it is apart: q4 against its command's fitted tracker."""
        return next((c for c in self.channels if c.apart), None)

    @property
    def consistent(self) -> bool:
        """Every judged channel within its limit and no window mean out of the band."""
        return all(c.consistent for c in self.judged) and self.mismatch.phase is None

    def excess(self, channels: frozenset[str] | None = None) -> float:
        """The judged channels' excess chi-square (of `channels` only, where given)."""
        return sum(c.excess for c in self.judged if channels is None or c.channel in channels)

    @property
    def failing(self) -> tuple[ChannelTest, ...]:
        """The judged channels above their limit, the worst (largest R / limit) first."""
        return tuple(sorted((c for c in self.judged if not c.consistent), key=lambda c: -c.reduced / c.limit))

    def summary(self) -> str:
        """'ab2_y reduced chi2 4.09 > 2.25' for the worst channel, or the located window, or 'within'."""
        if self.failing:
            c = self.failing[0]
            return f"reduced chi2 {c.reduced:.3g} in {c.channel}, above its noise limit {c.limit:.3g}"
        if self.mismatch.phase is not None:
            return (f"every reduced chi2 within its limit, but window means leave the noise band in the "
                    f"{self.mismatch.phase} from {self.mismatch.t_start:.2f} s")
        worst = max(self.judged, key=lambda c: c.reduced / c.limit)
        return (f"every reduced chi2 within its limit, the largest {worst.reduced:.3g} in {worst.channel} "
                f"against {worst.limit:.3g}")

    def to_json(self) -> dict:
        return {"consistent": self.consistent, "channels": {c.channel: c.to_json() for c in self.channels},
                "band_mismatch": self.mismatch.phase is not None}


def noise_test(prep: Prepared, pred: dict[str, np.ndarray], mismatch: Mismatch | None = None,
               servo: bool = False) -> NoiseTest:
    """The noise test of a model's predicted columns (`mismatch`: its located mismatch, if known).
    `servo`: the model predicts q4 from its command (a servo effect). Where it does not, its q4 is the
    command through the fitted linear tracker whatever the hop does (the hop replays the measured q4),
    so q4's test is the servo's own, apart (`ChannelTest.apart`): reported, not judged. A spring's
    load on the MuJoCo servo at a 60 deg/s release took q4 0.1 deg RMS off its tracker, above its
    one-step tolerance, and left the spring, which explained every pose, unexplained."""
    from scipy.special import chdtri, fdtri  # inverse survival of chi2, inverse CDF of F (not scipy.stats: 0.5 s)

    apart = JOINT if prep.has_joint_channel and not servo else None
    judged = tuple(c for c in prep.channels if c != apart)
    rest = prep.t < prep.toss_start_s
    level = ALPHA / len(prep.channels)
    tests = []
    for c in prep.channels:
        y = prep.observed[c]
        ok = np.isfinite(y)
        z = (y[ok] - pred[c][ok]) / band_sigma(prep, c)
        n = int(ok.sum())
        fixed = c == JOINT and band_sigma(prep, c) > prep.sigma[c]  # q4 against its encoder-step tolerance
        nu = math.inf if fixed else float(max(np.sum(ok & rest) - 3, 1))
        limit = float(chdtri(n, level)) / n if math.isinf(nu) else float(fdtri(n, nu, 1.0 - level))
        tests.append(ChannelTest(c, n, nu, float(np.sum(z * z)), limit, c == apart))
    if mismatch is None or not set(mismatch.channels) <= set(judged):
        mismatch = locate(prep, pred, judged)
    return NoiseTest(tuple(tests), mismatch)


def explained(nominal: NoiseTest, other: NoiseTest) -> float:
    """The share of the nominal model's excess chi-square (per channel, beyond the noise) that
    another model removes (1: all of it), on the channels `other` is judged by."""
    channels = frozenset(c.channel for c in other.judged)
    base = nominal.excess(channels)
    if base <= 0.0:
        return 1.0
    return float(min(max(1.0 - other.excess() / base, 0.0), 1.0))


def shape(t: np.ndarray, x: np.ndarray) -> str:
    """The form of a residual's window means x over times t [s]: the simplest of an offset, a
    step, a growing drift (or a fading offset) and an oscillation that explains SHAPE_EXPLAINS of
    its square; else 'irregular'."""
    total = float(np.sum(x * x))
    if x.size < 4 or total == 0.0:
        return "offset"
    tau = (t - t[0]) / max(t[-1] - t[0], 1e-9)

    def share(fitted: np.ndarray) -> float:
        return 1.0 - float(np.sum((x - fitted) ** 2)) / total

    offset = share(np.full_like(x, x.mean()))
    drift_fit = np.polyval(np.polyfit(tau, x, 2), tau)
    cut = min(range(2, x.size - 1), key=lambda k: np.sum((x[:k] - x[:k].mean()) ** 2)
              + np.sum((x[k:] - x[k:].mean()) ** 2))
    step = share(np.where(np.arange(x.size) < cut, x[:cut].mean(), x[cut:].mean()))
    drift = share(drift_fit)
    wave, period = _oscillation(t, x)
    if offset >= SHAPE_EXPLAINS:
        return "offset"
    if max(step, drift) >= SHAPE_EXPLAINS:
        if step > drift:
            return f"step at {t[cut]:.2f} s"
        ends = np.abs(drift_fit[[0, -1]])
        return "growing drift" if ends[1] >= ends[0] else "fading offset"
    if wave >= SHAPE_EXPLAINS:
        return f"oscillation (period about {period:.2g} s)"
    return "irregular"


def _oscillation(t: np.ndarray, x: np.ndarray) -> tuple[float, float]:
    """The share of x a sinusoid (with an offset and a slope) explains at its best period of at
    most the window / OSCILLATION_CYCLES, and that period [s]."""
    span = t[-1] - t[0]
    if span <= 0.0:
        return 0.0, math.nan
    best = (0.0, math.nan)
    for period in np.geomspace(span / OSCILLATION_CYCLES, 4.0 * np.median(np.diff(t)), 60):
        w = 2.0 * math.pi / period
        a = np.column_stack([np.ones_like(t), t - t[0], np.sin(w * t), np.cos(w * t)])
        coef = np.linalg.lstsq(a, x, rcond=None)[0]
        fitted = a @ coef
        s = 1.0 - float(np.sum((x - fitted) ** 2)) / float(np.sum(x * x))
        if s > best[0]:
            best = (s, float(period))
    return best


@dataclass(frozen=True)
class Where:
    """Where and how a model misses: phases, window, bodies (with their share of the misfit),
    channels, and each channel's residual shape."""

    phases: tuple[str, ...]
    t_start: float
    t_end: float
    bodies: dict[str, float]  # body -> its share of the excess chi-square, largest first
    channels: tuple[str, ...]
    shapes: dict[str, str]

    @property
    def main_bodies(self) -> tuple[str, ...]:
        """The bodies with at least a fifth of the misfit."""
        return tuple(b for b, s in self.bodies.items() if s >= 0.2)

    def describe(self) -> str:
        """'in the coast from 3.95 s to 8.00 s, mostly AB1 (80 % of the misfit): ab1_x growing drift, ...'."""
        share = ", ".join(f"{b} {s:.0%}" for b, s in self.bodies.items() if s >= 0.05)
        kinds = ", ".join(f"{c} {self.shapes[c]}" for c in self.channels)
        return (f"in the {' and '.join(self.phases)} from {self.t_start:.2f} s to {self.t_end:.2f} s, "
                f"{' and '.join(self.main_bodies)} (share of the misfit: {share}): {kinds}")

    def to_json(self) -> dict:
        return {"phases": list(self.phases), "t_start": self.t_start, "t_end": self.t_end,
                "bodies": list(self.main_bodies), "body_share": self.bodies, "channels": list(self.channels),
                "shapes": self.shapes}


def where(prep: Prepared, pred: dict[str, np.ndarray], test: NoiseTest) -> Where:
    """Where the model behind `test` (its columns `pred`) misses, and the residual's shape per channel."""
    m = test.mismatch
    failing = [c.channel for c in test.failing]
    channels = tuple(dict.fromkeys([*m.channels, *failing]))
    means = band(prep, pred, channels)
    phases = phase_of(prep, prep.t)
    shapes, spans = {}, []
    for c in channels:
        mean, level = means[c][1], means[c][2]
        out = np.abs(mean) > level
        if c == JOINT:
            out &= phases != "rest"
        if not np.any(out):  # above its noise on the whole (chi-square), no window out of the band
            out = phases != "rest"
        k = np.flatnonzero(out)
        span = slice(k[0], k[-1] + 1)
        spans.append((prep.t[k[0]], prep.t[k[-1]]))
        shapes[c] = shape(prep.t[span], mean[span])
    t0, t1 = min(s[0] for s in spans), max(s[1] for s in spans)
    inside = (prep.t >= t0) & (prep.t <= t1)
    in_phases = tuple(ph for ph in PHASES if np.any(inside & (phases == ph)))
    excess: dict[str, float] = {}
    for c in test.judged:
        excess[body_of(c.channel)] = excess.get(body_of(c.channel), 0.0) + c.excess
    total = sum(excess.values()) or 1.0
    bodies = {b: e / total for b, e in sorted(excess.items(), key=lambda kv: -kv[1])}
    return Where(in_phases, float(t0), float(t1), bodies, channels, shapes)


def described(f: Fit) -> str:
    """A fit's effects with their values: 'table_tilt (ax = 0.001 m/s^2, ay = -0.0007 m/s^2) and ...'."""
    def values(label: str) -> str:
        return ", ".join(f"{p} = {v:.4g} {f.units[label][p]}" for p, v in f.values[label].items())

    return " and ".join(f"{label} ({values(label)})" for label in f.effects)


@dataclass(frozen=True)
class Candidate:
    """A candidate model: its label, BIC against the nominal's, and the share of the misfit it explains."""

    label: str
    delta_bic: float
    explains: float

    def to_json(self) -> dict:
        return {"name": self.label, "delta_bic": self.delta_bic, "explains": self.explains}


@dataclass(frozen=True)
class Verdict:
    """The verdict's kind, its sentence and what it rests on."""

    kind: str  # "nominal", "named" or "unexplained"
    text: str
    nominal_test: NoiseTest
    tested: str  # the model `chosen_test` tested: the named effects, or the search's best (not named)
    chosen_test: NoiseTest
    where: Where | None  # for "unexplained"
    candidates: tuple[Candidate, ...]  # for "unexplained": the best by BIC
    best: Fit | None = None  # for "unexplained": the search's best, not named (it leaves the noise)

    @property
    def headline(self) -> str:
        """A short form for figure titles."""
        if self.kind == "nominal":
            return "verdict: nothing significant, the nominal model fits within the noise"
        if self.kind == "named":
            return f"verdict: {self.tested}, within the noise"
        w = self.where
        return (f"verdict: UNEXPLAINED mismatch, {' and '.join(w.phases)} {w.t_start:.1f}-{w.t_end:.1f} s, "
                f"{' and '.join(w.main_bodies)}")

    def to_json(self) -> dict:
        return {"kind": self.kind, "noise_test": {
                    "test": "per channel reduced chi2 (noise from the rest segment with the model's "
                            "accuracy; q4 in its band's unit) "
                            "against the F(n, nu) quantile at alpha / channels, and no window mean out of the band",
                    "alpha": ALPHA, "nominal": self.nominal_test.to_json(),
                    "best": {"model": self.tested, **self.chosen_test.to_json()}},
                "where": None if self.where is None else self.where.to_json(),
                "candidates": [c.to_json() for c in self.candidates],
                "best_not_named": None if self.best is None else {
                    "name": self.best.label, "params": self.best.values, "units": self.best.units,
                    "ci95": {e: {k: interval(v) for k, v in d.items()} for e, d in self.best.ci95.items()},
                    "explains": explained(self.nominal_test, self.chosen_test)}}


def judge(prep: Prepared, nominal: tuple[Fit, Columns, Mismatch], chosen: Fit, candidates: tuple[Fit, ...],
          test_of: Callable[[Fit], NoiseTest], named_text: str) -> Verdict:
    """The verdict on a search's result: `nominal` (fit, columns, located mismatch), `chosen` (the
    nominal where nothing was named), every candidate fitted (`test_of` gives a fit's noise test)
    and the sentence for named effects. An effect whose model still fails the noise test is not
    named: the verdict is then "unexplained". The servo's own test (`noise_test`), where it fails,
    is said beside whichever verdict."""
    f0, pred0, mismatch0 = nominal
    test0 = noise_test(prep, pred0, mismatch0)
    test1 = test0 if chosen is f0 else test_of(chosen)
    if chosen.effects and test1.consistent:
        return Verdict("named", named_text + f" Within the noise: {test1.summary()}." + _servo_text(test1), test0,
                       chosen.label, test1, None, ())
    # The nominal model with the stack as the rest shows it, or, where that fails, as its fit places
    # it (within the stack's bound, as every candidate is judged): the rest's estimate of the stack
    # has its own error (on a MuJoCo nominal flight it left ab1_x 0.35 noise levels off over the coast).
    if not test0.consistent and (placed := test_of(f0)).consistent:
        test0, test1 = placed, placed if chosen is f0 else test1
    servo = _servo_text(test0)
    if test0.consistent:  # (a best that lowers BIC but then leaves the noise band is no finding either)
        what = "the recording within its noise" if not servo else "the poses within their noise"
        return Verdict("nominal", f"Nothing significant: the nominal model explains {what} ({test0.summary()})."
                       + servo, test0, chosen.label, test1, None, ())
    best = sorted((f for f in candidates if f.effects), key=lambda f: f.bic)[:CANDIDATES]
    ranked = tuple(Candidate(f.label, f.bic - f0.bic, explained(test0, test1 if f is chosen else test_of(f)))
                   for f in best)
    w = where(prep, pred0, test0)
    named = (f" The search's best, {described(chosen)}, is not named: it explains {explained(test0, test1):.1%} of "
             f"the misfit but leaves {test1.summary()}." if chosen.effects else "")
    listed = "; ".join(f"{c.label} (BIC {c.delta_bic:+.0f}, explains {c.explains:.1%})" for c in ranked)
    text = (f"Unexplained mismatch: the nominal model misses the recording ({test0.summary()}) and no candidate "
            f"explains it within the noise. The misfit is {w.describe()}.{named}"
            + (f" Best candidates: {listed}." if listed else "") + servo)
    return Verdict("unexplained", text, test0, chosen.label, test1, w, ranked, chosen if chosen.effects else None)


def _servo_text(test: NoiseTest) -> str:
    """The verdict's sentence where the servo's own test (q4 against its tracker) fails, else ''."""
    s = test.servo
    if s is None or s.consistent:
        return ""
    return (f" The joint q4 leaves its command's fitted linear tracker (reduced chi2 {s.reduced:.3g}, above its "
            f"limit {s.limit:.3g}): the servo tracks otherwise than a linear filter of its command (a load, "
            "backlash, friction); the hop's diagnosis replays the measured q4 and does not rest on it.")
