"""Diagnose a recording: where it leaves the nominal model, which left-out physics explains it.

Pipeline (issue 5):
1. prepare: the toss start, the rest segment's stack configuration and noise level,
   the release time, and the joint motion to replay (the measured q4, else q4_cmd).
2. predict with the nominal model (hopplan.predict, the joint replayed) and locate the
   mismatch per channel and phase (rest, toss, coast), with its shape.
3. fit every candidate effect of effects.LIBRARY by least squares on the simulated
   trajectories, compare by BIC (chi-square with the measured noise + k ln N), then a
   forward search for a second effect. An effect is named only when it improves the
   fit clearly: BIC lower by SIGNIFICANT_DBIC and by SIGNIFICANT_FRACTION of the
   nominal misfit, so that a real engine's small imperfections are not named.
   coupling_compliance (a ringing ODE, ~15 ms per evaluation, a few hundred of them) is
   fitted only where AB2's heading is still out of its band after the forward search of the
   others, started from a scan over the stiffness on the toss's first second, a window that then
   doubles.
4. report: parameters with 95 % intervals (from the Jacobian, widened by the fit's
   reduced chi-square when above 1, and combined with MODEL_REL_ERROR of the value or of the
   parameter's typical size: the replayed joint's own error, which the study measures), RMS
   per channel before and after, warnings where parameters cannot be told apart.

Every model fits nuisances with Gaussian priors (`Nuisance`): the joint rate at separation
(the encoder's rate is the replay's least certain number), of the encoder's size, and with a
compliant q6 the ringing's state after separation (its phase hangs on the joint's release
transient, which the smoothed replay rounds off), which the candidate's k counts. The
measured joint against its command is a channel of its own: nominally it tracks the
command up to a fitted lag (q4 = cmd - b qd_cmd - a qdd_cmd), which any well-tracking
servo meets; servo_slowdown replaces that with its own joint motion.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import OptimizeResult, least_squares

from hopplan import predict as predictor
from hopplan.commands import make_command
from hopplan.diagnose.effects import LIBRARY, Effect, Scenario, SlowdownProfile, scenario_of
from hopplan.diagnose.replay import Replay, tracking_basis
from hopplan.errors import HopplanError, InputError
from hopplan.io.recording import POSE_COLUMNS, Recording
from hopplan.model import LINKS, HopModel, model_of
from hopplan.problem import Problem
from hopplan.scenario import Stack
from hopplan.simulate import simulate

CHANNELS = POSE_COLUMNS
JOINT = "q4"
SIGNIFICANT_DBIC = 25.0  # an effect must lower BIC by at least this much, and by
SIGNIFICANT_PER_SAMPLE = 0.05  # this much per residual (a real engine's small misfit is spread wide) ...
SIGNIFICANT_FRACTION = 0.15  # ... and remove this fraction of the nominal model's excess misfit
MIN_REST_S = 0.2
NOISE_FLOOR = {"m": 2e-5, "rad": 2e-4}
PAIR_SHORTLIST = 3  # the forward search tries the best single with the next best few
AMBIGUOUS_DBIC = 10.0  # another single this close in BIC explains the recording about as well
MODEL_REL_ERROR = 0.04  # error the replayed-joint model adds, relative to the value or at least the
#                        parameter's typical size (calibrated on the study, results/diagnose)
CORRELATED = 0.95  # |correlation| above which two parameters cannot be told apart
BAND_WINDOW_S = 0.5  # residual smoothing window of the mismatch location
BAND_Z = 6.0  # a smoothed residual beyond this many of its standard errors leaves the noise band
JOINT_BAND = 3.0  # q4 leaves its band where it departs from the tracker by 3 encoder steps
TRACKING_LAGS = 2  # the nominal servo: q4 = cmd + FIR on the command TRACKING_LAGS steps back ...
TRACKING_STEP_S = 0.05  # ... of this length, plus an offset


@dataclass(frozen=True, eq=False)
class Prepared:
    """A recording made ready for fitting (recording clock throughout)."""

    recording: Recording
    problem: Problem
    t: np.ndarray
    observed: dict[str, np.ndarray]  # pose channels and q4 (NaN: dropped)
    sigma: dict[str, float]  # noise per channel (rest segment)
    toss_start_s: float
    release_time_s: float
    release_source: str
    stack: Stack
    joint: Replay  # the joint motion the vehicles are predicted with
    joint_source: str  # "q4" (measured) or "q4_cmd"
    command: Replay | None  # the q4_cmd column, interpolated
    tracking: np.ndarray | None  # q4 as the command through the fitted linear tracker (nominal servo)
    release_angle_rad: float
    rate_prior_rad_s: float
    notes: tuple[str, ...] = ()
    models: dict = field(default_factory=dict, repr=False)  # masses -> HopModel (each with its caches)
    scans: dict = field(default_factory=dict, repr=False)  # effect label -> start found by a scan

    @functools.cached_property
    def replay(self) -> Replay:
        """The joint on the toss clock (t = 0: toss start on the joint clock)."""
        return self.joint.shifted(self.toss_start_s)

    @functools.cached_property
    def command_grid(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The command (or, without one, the replayed joint) on a 2.5 ms toss-clock grid: t, q, qd."""
        src = self.command if self.command is not None else self.joint
        t = np.arange(0.0, self.t[-1] - self.toss_start_s + 0.01, 0.0025)
        return (t, *src.values(t + self.toss_start_s))

    @property
    def channels(self) -> tuple[str, ...]:
        return CHANNELS + ((JOINT,) if self.has_joint_channel else ())

    @property
    def has_joint_channel(self) -> bool:
        return self.joint_source == "q4" and self.command is not None


def _rest_fit(x: np.ndarray, t: np.ndarray) -> tuple[float, float, float]:
    """The rest segment: (mean, noise about a quadratic, drift of that quadratic over the segment).

    A still stack drifts within the noise; one that an external force already moves shows its
    drift, which the diagnosis reports (the mean is the stack's pose: the model starts at rest)."""
    ok = np.isfinite(x)
    if ok.sum() < 8:
        return math.nan, math.nan, 0.0
    tm = t[ok].mean()
    coef = np.polyfit(t[ok] - tm, x[ok], 2)
    fit = np.polyval(coef, t[ok] - tm)
    return float(np.mean(x[ok])), float(np.std(x[ok] - fit, ddof=3)), float(abs(fit[-1] - fit[0]))


def _diff_noise(x: np.ndarray) -> float:
    """Noise from second differences (smooth motion at 100 Hz has almost none of its own)."""
    d2 = np.diff(x[np.isfinite(x)], 2)
    return float(1.4826 * np.median(np.abs(d2 - np.median(d2))) / math.sqrt(6.0))


ONSET_STEPS = 8.0  # the onset fit reads the joint until it has moved this many thresholds


def _toss_start(t: np.ndarray, q: np.ndarray, threshold: float) -> float:
    """When the joint leaves its starting value. A jerk-limited start moves as (t - t0)^3, so the
    cube root of the motion is a straight line through t0: fitted to the samples from the first
    departure beyond `threshold` until ONSET_STEPS thresholds (an encoder's steps: each sample is
    within half a step, the line's intercept within a few ms), else the sample before departing."""
    ok = np.isfinite(q)
    tq, qq = t[ok], q[ok]
    moved = np.flatnonzero(np.abs(qq - qq[0]) > threshold)
    if moved.size == 0:
        raise InputError("the joint never moves: no toss in this recording")
    k = moved[0]
    fallback = float(tq[max(k - 1, 0)])
    q0 = float(np.median(qq[: max(k, 1)]))
    d = np.abs(qq[k:] - q0)
    n = int(np.argmax(d > ONSET_STEPS * threshold)) if np.any(d > ONSET_STEPS * threshold) else d.size
    if n < 3:
        return fallback
    slope, intercept = np.polyfit(tq[k:k + n], np.cbrt(d[:n]), 1)
    t0 = -intercept / slope if slope > 0 else math.nan
    return float(t0) if tq[max(k - 1, 0)] - 0.2 <= t0 <= tq[k] else fallback


def prepare(recording: Recording, problem: Problem) -> Prepared:
    """Toss start, rest-segment stack and noise, release time, and the joint to replay."""
    rec, t = recording, recording.t
    notes: list[str] = []
    res = math.radians(problem.servo.encoder_resolution_deg)
    has_q4, has_cmd = rec.has("q4"), rec.has("q4_cmd")
    if not (has_q4 or has_cmd):
        raise InputError(f"{rec.label}: neither q4 nor q4_cmd is recorded: the joint motion is unknown")
    command = None
    if has_cmd:
        qc = rec.columns["q4_cmd"]
        ok = np.isfinite(qc)
        command = Replay.from_samples(t[ok], qc[ok])  # GCV: exact where the stamps are, smooth where they jitter
        t0 = _toss_start(t, qc, 1e-7)
    else:
        t0 = _toss_start(t, rec.columns["q4"], 1.5 * res)
    observed = {c: rec.columns[c] for c in CHANNELS}
    if has_q4:
        observed[JOINT] = rec.columns["q4"]

    rest = t < t0 - 0.05
    long_rest = np.sum(rest) >= MIN_REST_S * 100
    if not long_rest:
        notes.append(f"rest segment before the toss is short ({np.sum(rest)} samples): the noise level "
                     f"comes from second differences and the stack from the first samples")
        rest = np.arange(t.size) < max(8, np.sum(rest))
    sigma: dict[str, float] = {}
    at_start: dict[str, float] = {}
    for c, x in observed.items():
        unit = "rad" if c.endswith("theta") or c == JOINT else "m"
        at_start[c], s, drift = _rest_fit(x[rest], t[rest])
        if not long_rest or not math.isfinite(s):
            s = _diff_noise(x)
        floor = res / math.sqrt(12.0) if c == JOINT else NOISE_FLOOR[unit]
        sigma[c] = max(s, floor)
        if c != JOINT and long_rest and drift > 10.0 * sigma[c] / math.sqrt(np.sum(rest)):
            notes.append(f"{c} drifts by {drift * (1e3 if unit == 'm' else math.degrees(1.0)):.3g} "
                         f"{'mm' if unit == 'm' else 'deg'} during the rest segment: something moves the "
                         f"stack before the toss (the model starts it at rest at the toss start)")

    release_angle = rec.release_angle_rad
    if rec.release_time_s is not None:
        t_rel, rel_source = rec.release_time_s, "header"
    else:
        rough = command if command is not None else Replay.from_samples(t, rec.columns["q4"])
        t_rel = _crossing(rough, t, t0, release_angle, rec.start_angle_rad)
        rel_source = f"{'q4_cmd' if command is not None else 'q4'} reaches the release angle"
    if not t0 < t_rel < t[-1]:
        raise InputError(f"{rec.label}: release_time {t_rel:g} s is not between the toss start "
                         f"({t0:.3f} s) and the last sample ({t[-1]:g} s)")
    tracking = None
    if has_q4 and command is not None:
        joint, tracking = _track(t, rec.columns["q4"], command)
        source = "q4"
    elif has_q4:
        q = rec.columns["q4"]
        joint = Replay.from_pieces([_smooth(t, q)], [])
        source = "q4"
    stack = _stack(problem, {c: at_start[c] for c in CHANNELS},
                   float((joint if has_q4 else command).values(np.array([t0]))[0][0]), sigma)
    if not has_q4:
        joint, source = _servo_joint(problem, rec, command, stack, t0, t_rel, notes), "q4_cmd"
    else:  # the rest shows the encoder still; in motion its timing's jitter shows too
        moving = rec.columns["q4"][t > t0] - joint.values(t[t > t0])[0]
        in_motion = _diff_noise(moving)
        if in_motion > 1.5 * sigma[JOINT]:
            notes.append(f"q4 is noisier in motion ({math.degrees(in_motion):.3g} deg) than at rest "
                         f"({math.degrees(sigma[JOINT]):.3g} deg): its samples' timing jitters; the larger is used")
        sigma[JOINT] = max(sigma[JOINT], in_motion)
    # The rate a replay gives at release is uncertain by about the encoder noise over ~0.1 s.
    rate_prior = (sigma.get(JOINT, res) * 6.0 if has_q4 else 0.1 * abs(joint.values(np.array([t_rel]))[1][0]))
    return Prepared(rec, problem, t, observed, sigma, t0, t_rel, rel_source, stack, joint, source, command,
                    tracking, release_angle, max(rate_prior, 1e-4), tuple(notes))


def _smooth(t: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    ok = np.isfinite(q)
    sp = make_smoothing_spline(t[ok], q[ok])
    return t, sp(t)


def _servo_joint(problem: Problem, rec: Recording, command: Replay, stack: Stack, t0: float, t_rel: float,
                 notes: list[str]) -> Replay:
    """Without a measured joint: q4 from the command through the problem's servo model (simulate).

    The command is remade with Ruckig from the header's angles and the recorded command's rate
    at release; if that does not reproduce the recorded command, the command itself is replayed.
    """
    t = rec.t
    rate = abs(float(command.values(np.array([t_rel]))[1][0]))
    try:
        cmd = make_command(problem, rec.start_angle_rad, rec.release_angle_rad, rate)
    except HopplanError as exc:
        notes.append(f"q4 replayed from q4_cmd as if tracked exactly: the command cannot be remade ({exc})")
        return command
    after = t > t0
    remade = np.array([cmd.at(x)[0] for x in t[after] - t0])
    if np.nanmax(np.abs(remade - rec.columns["q4_cmd"][after])) > math.radians(0.5):
        notes.append("q4 replayed from q4_cmd as if tracked exactly: the remade command differs from it")
        return command
    times = np.concatenate([[0.0], t[after] - t0])
    hop = simulate(model_of(problem), cmd, stack=stack, release_time_s=t_rel - t0, times=times)
    notes.append(f"q4 is not recorded: predicted from q4_cmd through the {hop.servo} servo model")
    return Replay.from_samples(times + t0, hop.columns["q4"], lam=1e-12)


def _track(t: np.ndarray, q4: np.ndarray, command: Replay) -> tuple[Replay, np.ndarray]:
    """The joint as its command through a fitted linear tracker plus the smoothed remainder;
    returns the replay and the tracker's q4 (the joint channel's nominal prediction)."""
    cmd = command.values(t)[0]
    basis = tracking_basis(lambda x: command.values(x)[0], t, TRACKING_LAGS, TRACKING_STEP_S)
    ok = np.isfinite(q4)
    coef, *_ = np.linalg.lstsq(basis[ok], (q4 - cmd)[ok], rcond=None)
    tracked = cmd + basis @ coef
    _, smooth = _smooth(t, q4 - tracked)
    return Replay.from_pieces([(t, tracked + smooth)], []), tracked


def _crossing(joint: Replay, t: np.ndarray, t0: float, angle: float, start: float) -> float:
    tt = np.arange(t0, t[-1], 0.001)
    q, _ = joint.values(tt)
    sign = 1.0 if angle >= start else -1.0
    k = np.flatnonzero(sign * (q - angle) >= 0)
    if k.size == 0:
        raise InputError("the joint never reaches the release angle and the header has no release_time")
    return float(tt[k[0]])


def _stack(problem: Problem, m: dict[str, float], q4: float, sigma: dict[str, float]) -> Stack:
    """Stack at the toss start: AB1's pose from the rest fit; q5, q6 from where AB2 sits relative to AB1."""
    model = model_of(problem)
    th1 = m["ab1_theta"]

    def res(x: np.ndarray) -> np.ndarray:
        sh = predictor.shape(model, LINKS, np.array([q4]), x[0], x[1], cached=False)
        c, s = math.cos(th1), math.sin(th1)
        p = sh.rel["L4"][0] - sh.rel["L1"][0]
        px, py = m["ab1_x"] + c * p[0] - s * p[1], m["ab1_y"] + s * p[0] + c * p[1]
        return np.array([(px - m["ab2_x"]) / sigma["ab2_x"], (py - m["ab2_y"]) / sigma["ab2_y"],
                         (th1 + q4 + x[0] + x[1] - m["ab2_theta"]) / sigma["ab2_theta"]])

    x0 = np.array([problem.joints.q5.initial, problem.joints.q6.initial])
    sol = least_squares(res, x0)
    return Stack(m["ab1_x"], m["ab1_y"], th1, q4, float(sol.x[0]), float(sol.x[1]))


# --------------------------------------------------------------------------- models


@dataclass(frozen=True, eq=False)
class Candidate:
    """A set of effects fitted together (empty: the nominal model)."""

    effects: tuple[Effect, ...]

    @property
    def label(self) -> str:
        return " + ".join(e.label for e in self.effects) or "nominal"

    @property
    def params(self) -> list[tuple[Effect, object]]:
        return [(e, p) for e in self.effects for p in e.params]

    @property
    def rings(self) -> bool:
        """q6 is a spring here: the ringing's state is a nuisance of the fit."""
        return any(e.name == "coupling_compliance" for e in self.effects)

    def scenario(self, x: np.ndarray) -> Scenario:
        values, k = [], 0
        for e in self.effects:
            n = len(e.params)
            values.append((e, {p.name: float(v) for p, v in zip(e.params, x[k:k + n], strict=True)}))
            k += n
        return scenario_of(values)


@dataclass(frozen=True)
class Nuisance:
    """What a fit estimates besides its effects: the replay's least certain numbers at separation."""

    rate_rad_s: float = 0.0  # added to the joint rate where the momenta are taken
    q6_rad: float = 0.0  # with a compliant q6: added to AB2's ringing state, momentum unchanged
    q6_rate_rad_s: float = 0.0

    @property
    def ringing(self) -> tuple[float, float]:
        return self.q6_rad, self.q6_rate_rad_s


NUISANCE_NAMES = ("rate_offset", "ringing_q6", "ringing_q6_rate")
RINGING_PRIOR = 10.0  # the ringing offsets' priors: this many times the joint's noise and rate prior


def _priors(prep: Prepared, cand: Candidate) -> np.ndarray:
    """Prior standard deviations of the candidate's nuisances (Nuisance's order; the ringing's
    only where q6 is a spring)."""
    rate = prep.rate_prior_rad_s
    if not cand.rings:
        return np.array([rate])
    q4_noise = prep.sigma.get(JOINT, math.radians(prep.problem.servo.encoder_resolution_deg) / math.sqrt(12.0))
    return np.array([rate, RINGING_PRIOR * q4_noise, RINGING_PRIOR * rate])


def predict(prep: Prepared, scenario: Scenario, nuisance: Nuisance = Nuisance(),
            t: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Pose channels (and q4 where measured) at recording times t under a scenario."""
    t = prep.t if t is None else t
    origin = prep.toss_start_s - scenario.joint_delay_s  # toss start on the mocap clock (t0: joint clock)
    slowdown = _slowdown(prep, scenario) if scenario.slowdown is not None else None
    profile = prep.replay  # q4 at toss time tau: the joint column at tau + t0
    if slowdown is not None and prep.joint_source == "q4_cmd":
        profile = slowdown
    out = predictor.predict(_model(prep, scenario), prep.stack, profile, t - origin, prep.release_time_s - origin,
                            scenario.physics, rate_offset_rad_s=nuisance.rate_rad_s, ringing_offset=nuisance.ringing)
    if prep.has_joint_channel:
        out[JOINT] = _joint_prediction(prep, slowdown, t)
    return out


def _model(prep: Prepared, scenario: Scenario) -> HopModel:
    """One model (and so one set of caches) per set of masses, made from the nominal one by
    `with_mass` (which shares what depends on the geometry alone)."""
    masses = scenario.masses_kg
    if () not in prep.models:
        prep.models[()] = HopModel(prep.problem)
    if masses not in prep.models:
        model = prep.models[()]
        for link, kg in masses:
            model = model.with_mass(link, kg)
        prep.models[masses] = model
    return prep.models[masses]


def _slowdown(prep: Prepared, scenario: Scenario) -> SlowdownProfile:
    return SlowdownProfile(scenario.slowdown, prep.release_angle_rad, *prep.command_grid)


def _joint_prediction(prep: Prepared, slowdown: SlowdownProfile | None, t: np.ndarray) -> np.ndarray:
    """q4 from its command: the fitted linear tracker (nominal), or the slowed servo's motion."""
    if slowdown is not None:
        return slowdown.values(t - prep.toss_start_s)[0]
    return np.interp(t, prep.t, prep.tracking)


def _residuals(prep: Prepared, cand: Candidate, x: np.ndarray, until_s: float | None = None) -> np.ndarray:
    """Weighted residuals of every channel (up to `until_s` [s] where given), then the nuisances'
    priors; x: the candidate's parameters, then its nuisances."""
    t = prep.t if until_s is None else prep.t[prep.t <= until_s]
    k = len(cand.params)
    pred = predict(prep, cand.scenario(x[:k]), Nuisance(*x[k:]), t)
    parts = []
    for c in prep.channels:
        y = prep.observed[c][: t.size]
        ok = np.isfinite(y)
        parts.append((y[ok] - pred[c][ok]) / prep.sigma[c])
    parts.append(x[k:] / _priors(prep, cand))
    return np.concatenate(parts)


@dataclass(frozen=True)
class Fit:
    """One candidate fitted to the recording."""

    label: str
    effects: tuple[str, ...]
    values: dict[str, dict[str, float]]  # effect label -> parameter -> value
    ci95: dict[str, dict[str, tuple[float, float]]]
    units: dict[str, dict[str, str]]
    chi2: float
    n: int
    k: int
    nuisance: Nuisance
    warnings: tuple[str, ...]
    x: tuple[float, ...] = field(repr=False)
    confounded: tuple[int, ...] = ()  # effect parameters nearly confounded with another variable

    @property
    def bic(self) -> float:
        return self.chi2 + self.k * math.log(self.n)

    def to_json(self) -> dict:
        return {"label": self.label, "params": self.values, "ci95": {e: {p: _interval(v) for p, v in d.items()}
                                                                       for e, d in self.ci95.items()},
                "units": self.units, "chi2": self.chi2, "n": self.n, "k": self.k, "bic": self.bic,
                "rate_offset_deg_s": math.degrees(self.nuisance.rate_rad_s),
                **({"ringing_offset": {"q6_deg": math.degrees(self.nuisance.q6_rad),
                                       "q6_rate_deg_s": math.degrees(self.nuisance.q6_rate_rad_s)}}
                   if any(self.nuisance.ringing) else {}),
                "warnings": list(self.warnings)}


def _interval(v: tuple[float, float]) -> list[float] | None:
    """A 95 % interval for JSON; None where the parameter is not determined."""
    return list(v) if all(math.isfinite(x) for x in v) else None


def _starts(prep: Prepared, cand: Candidate) -> list[np.ndarray]:
    """Starting points: each effect's own, and a few more for the ones with several minima."""
    base = [s for e in cand.effects for s in e.start]
    starts = [np.array(base, dtype=float)]
    for i, e in enumerate(cand.effects):
        k = sum(len(x.params) for x in cand.effects[:i])
        extra: list[tuple[float, ...]] = []
        if e.name == "release_delay":
            extra = [(0.1,)]
        elif e.name == "servo_slowdown":
            extra = [(1.0, 1.0), (10.0, 0.3)]
        elif e.name == "time_offset":
            extra = [(0.05,), (-0.05,)]
        elif e.name == "coupling_compliance":  # one start: the best of a scan over the stiffness
            if e.label not in prep.scans:
                prep.scans[e.label] = _compliance_scan(prep, e)
            starts[0][k:k + 2] = prep.scans[e.label]
        for ex in extra:
            s = starts[0].copy()
            s[k:k + len(ex)] = ex
            starts.append(s)
    return starts


COMPLIANCE_SCAN = tuple((float(k), float(z * math.sqrt(k) * 0.1)) for k in np.geomspace(2.0, 3000.0, 40)
                        for z in (0.3, 1.0, 3.0))  # (k, c): c from a damping-ratio-like factor
COMPLIANCE_WINDOWS_S = (1.0, 2.0, 4.0, 8.0, 16.0)  # from the toss start: the scan sees the first, the fits
#                                                   that follow it each next one


def _compliance_scan(prep: Prepared, effect: Effect) -> tuple[float, float]:
    """Where to start the q6 spring's fit. Over a long run the ringing's phase makes the misfit a
    comb of narrow valleys in k (one per period gained), so scan on the toss's first second, where
    the valleys are wide, then follow the valley while the window doubles."""
    cand = Candidate((effect,))
    scale, lo, hi = _layout(prep, cand)
    nuisances = np.zeros(len(scale) - 2)

    def cost(kc: np.ndarray, until: float) -> np.ndarray:
        return _residuals(prep, cand, np.append(kc, nuisances), until)

    until = prep.toss_start_s + COMPLIANCE_WINDOWS_S[0]
    z = np.array(min(COMPLIANCE_SCAN, key=lambda kc: float(np.sum(cost(np.array(kc), until) ** 2)))) / scale[:2]
    for window in COMPLIANCE_WINDOWS_S[1:]:  # up to the release: the coast needs the ringing nuisances
        until = min(prep.toss_start_s + window, prep.release_time_s)
        z = least_squares(lambda zz, until=until: cost(zz * scale[:2], until), z, bounds=(lo[:2], hi[:2]),
                          diff_step=1e-4, max_nfev=20).x
        if until >= prep.release_time_s:
            break
    return tuple(float(v) for v in z * scale[:2])


# A ringing ODE's misfit is smooth only to about its integrator's tolerance: its fits take
# finite differences ten times wider and stop where the cost changes by less than 3e-6 of
# itself (a small share of one unit of chi-square, about the integrator's noise).
SLOW_TOLERANCES = {"diff_step": 1e-3, "ftol": 3e-6, "xtol": 1e-6, "x_scale": 1.0}


def _layout(prep: Prepared, cand: Candidate) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scale, lower and upper bounds (in scales) of a fit's variables: parameters, then nuisances."""
    specs = [p for _, p in cand.params]
    priors = _priors(prep, cand)
    scale = np.array([p.scale for p in specs] + list(priors))
    lo = np.array([p.lo for p in specs] + list(-20 * priors)) / scale
    hi = np.array([p.hi for p in specs] + list(20 * priors)) / scale
    return scale, lo, hi


def fit(prep: Prepared, cand: Candidate, start: np.ndarray | None = None) -> Fit:
    """Least squares over the candidate's parameters and its nuisances (scaled variables), from
    `start` (parameters) where given and from the effects' own starts; a slow candidate (a q6
    spring) only from `start` where given."""
    scale, lo, hi = _layout(prep, cand)
    k = len(cand.params)
    n_nuisance = len(scale) - k

    def fun(z: np.ndarray) -> np.ndarray:
        return _residuals(prep, cand, z * scale)

    slow = any(e.name in ON_DEMAND for e in cand.effects)
    starts = [] if start is None else [start]
    if start is None or not slow:
        starts += _starts(prep, cand)
    # A spring's fit first frees all the rest with (k, c) held: those evaluations reuse the toss.
    held = np.array([e.name in ON_DEMAND for e, _ in cand.params] + [False] * n_nuisance)
    best = None
    for s in starts:
        z0 = np.clip(np.append(s, np.zeros(n_nuisance)) / scale, lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
        if slow:
            z0 = _refit(fun, z0, ~held, lo, hi, **SLOW_TOLERANCES).x
        sol = least_squares(fun, z0, bounds=(lo, hi), max_nfev=(10 if slow else 40) * (len(z0) + 1),
                            **(SLOW_TOLERANCES if slow else {"diff_step": 1e-4, "x_scale": 1.0}))
        if best is None or sol.cost < best.cost:
            best = sol
    x = best.x * scale
    r = best.fun
    chi2 = float(np.sum(r[:-n_nuisance] ** 2))
    n = r.size - n_nuisance
    k_bic = k + n_nuisance - 1  # every model fits the rate; the ringing's state counts
    values: dict[str, dict[str, float]] = {}
    ci: dict[str, dict[str, tuple[float, float]]] = {}
    units: dict[str, dict[str, str]] = {}
    warnings: list[str] = []
    cov = _covariance(best.jac, scale, chi2 / max(n - k_bic - 1, 1))
    names = [f"{e.label}.{p.name}" for e, p in cand.params] + list(NUISANCE_NAMES[:n_nuisance])
    for i, (e, p) in enumerate(cand.params):
        stat = 1.96 * math.sqrt(max(cov[i, i], 0.0)) if cov is not None else math.inf
        half = math.hypot(stat, MODEL_REL_ERROR * max(abs(x[i]), p.scale))
        values.setdefault(e.label, {})[p.name] = float(x[i])
        ci.setdefault(e.label, {})[p.name] = (float(x[i] - half), float(x[i] + half))
        units.setdefault(e.label, {})[p.name] = p.unit
        if np.isclose(x[i], p.lo, atol=1e-6 * p.scale) or np.isclose(x[i], p.hi, atol=1e-6 * p.scale):
            warnings.append(f"{e.label}: {p.name} ended at its bound {x[i]:.4g} {p.unit}")
    confounded: set[int] = set()
    if cov is None:
        warnings.append(f"{cand.label}: the parameters cannot be told apart (singular Jacobian)")
    else:
        d = np.sqrt(np.clip(np.diag(cov), 1e-300, None))
        corr = cov / np.outer(d, d)
        for i in range(len(names)):
            for j in range(i + 1, len(names)):
                if abs(corr[i, j]) > CORRELATED:
                    warnings.append(f"{names[i]} and {names[j]} cannot be told apart "
                                    f"(correlation {corr[i, j]:+.3f})")
                    confounded |= {m for m in (i, j) if m < k}
    return Fit(cand.label, tuple(e.label for e in cand.effects), values, ci, units, chi2, n, k_bic,
               Nuisance(*x[k:]), tuple(warnings), tuple(float(v) for v in x), tuple(sorted(confounded)))


PROFILE_LEVEL = 3.84  # chi-square with one degree of freedom at 95 %
PROFILE_BISECTIONS = 5


def profiled(prep: Prepared, cand: Candidate, f: Fit) -> Fit:
    """A confounded parameter's linear interval can be far too narrow where the misfit is not
    quadratic: widen it to the profile-likelihood interval (the parameter held at a value, all
    the rest refitted, out to where the objective has risen by PROFILE_LEVEL reduced chi2)."""
    if not f.confounded:
        return f
    scale, lo, hi = _layout(prep, cand)
    z_best = np.array(f.x) / scale
    s2 = max(f.chi2 / max(f.n - f.k - 1, 1), 1.0)
    level = float(np.sum(_residuals(prep, cand, z_best * scale) ** 2)) + PROFILE_LEVEL * s2

    def objective(i: int, zi: float) -> float:
        z = z_best.copy()
        z[i] = zi
        return 2.0 * _refit(lambda zz: _residuals(prep, cand, zz * scale), z, np.arange(z.size) != i, lo, hi,
                            diff_step=1e-4).cost

    ci = {e: dict(v) for e, v in f.ci95.items()}
    for i in f.confounded:
        e, p = cand.params[i]
        a_lo, a_hi = ci[e.label][p.name]
        ends = []
        for sign, linear in ((-1.0, a_lo), (1.0, a_hi)):
            inside, step = z_best[i], max(abs(linear / scale[i] - z_best[i]), 1e-6)
            bound = lo[i] if sign < 0 else hi[i]
            outside = z_best[i] + sign * step
            while sign * (bound - outside) > 0 and objective(i, outside) < level:  # expand to bracket
                inside, outside, step = outside, outside + sign * 2 * step, 2 * step
            outside = bound if sign * (outside - bound) > 0 else outside
            for _ in range(PROFILE_BISECTIONS):
                mid = 0.5 * (inside + outside)
                inside, outside = (mid, outside) if objective(i, mid) < level else (inside, mid)
            ends.append(outside * scale[i])
        ci[e.label][p.name] = (float(min(a_lo, ends[0])), float(max(a_hi, ends[1])))
    return dataclasses.replace(f, ci95=ci)


def _refit(fun: Callable[[np.ndarray], np.ndarray], z: np.ndarray, free: np.ndarray, lo: np.ndarray,
           hi: np.ndarray, **opts: object) -> OptimizeResult:
    """Least squares over the variables `free` (a mask) only, the others held at z; the result's
    x is the whole vector."""

    def sub(zf: np.ndarray) -> np.ndarray:
        zz = z.copy()
        zz[free] = zf
        return fun(zz)

    sol = least_squares(sub, z[free], bounds=(lo[free], hi[free]), **opts)
    whole = z.copy()
    whole[free] = sol.x
    sol.x = whole
    return sol


def _covariance(jac: np.ndarray, scale: np.ndarray, reduced_chi2: float) -> np.ndarray | None:
    """Parameter covariance from the Jacobian (scaled variables), widened if the fit is poor."""
    jtj = jac.T @ jac
    try:
        cov_z = np.linalg.inv(jtj)
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(cov_z)) or np.linalg.cond(jtj) > 1e14:
        return None
    return cov_z * np.outer(scale, scale) * max(reduced_chi2, 1.0)


# --------------------------------------------------------------------------- locate


@dataclass(frozen=True)
class Mismatch:
    """Where the nominal model leaves the noise band, and what the residual looks like."""

    phase: str | None  # rest, toss, coast; None: nowhere
    t_start: float | None
    t_end: float | None
    channels: tuple[str, ...]
    by_phase: dict[str, list[str]]
    shapes: tuple[str, ...]

    def to_json(self) -> dict:
        return {"phase": self.phase, "t_start": self.t_start, "t_end": self.t_end,
                "channels": list(self.channels), "by_phase": self.by_phase, "shapes": list(self.shapes)}


def phase_of(prep: Prepared, t: np.ndarray) -> np.ndarray:
    return np.where(t < prep.toss_start_s, "rest", np.where(t <= prep.release_time_s, "toss", "coast"))


def _band_sigma(prep: Prepared, c: str) -> float:
    """The noise band's unit: the channel's noise; for q4 at least one encoder step (a real servo
    tracks its command well but not perfectly, within about a step of the fitted tracker)."""
    if c != JOINT:
        return prep.sigma[c]
    return max(prep.sigma[c], math.radians(prep.problem.servo.encoder_resolution_deg))


def band(prep: Prepared, pred: dict[str, np.ndarray]) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per channel: the residual in units of its band sigma (`_band_sigma`), its BAND_WINDOW_S mean
    within each phase (no window straddles two), and the level that mean leaves the band at."""
    t = prep.t
    w = max(3, round(BAND_WINDOW_S / np.median(np.diff(t))))
    phases = phase_of(prep, t)
    out = {}
    for c in prep.channels:
        z = (prep.observed[c] - pred[c]) / _band_sigma(prep, c)
        z0 = np.where(np.isfinite(z), z, 0.0)
        mean = np.zeros_like(z0)
        for ph in ("rest", "toss", "coast"):
            m = phases == ph
            if np.any(m):
                k = min(w, int(m.sum()))
                mean[m] = np.convolve(z0[m], np.ones(k) / k, mode="same")
        # q4 is smooth by nature: it leaves its band 3 encoder steps off the tracker; a pose channel
        # where its window mean is BAND_Z of that mean's standard errors off.
        out[c] = (z, mean, JOINT_BAND if c == JOINT else BAND_Z / math.sqrt(w))
    return out


def locate(prep: Prepared, pred: dict[str, np.ndarray]) -> Mismatch:
    """Per channel and phase, where the residual's window mean leaves the noise band; its shape."""
    t = prep.t
    phases = phase_of(prep, t)
    first: dict[str, float] = {}
    last: dict[str, float] = {}
    by_phase: dict[str, list[str]] = {"rest": [], "toss": [], "coast": []}
    for c, (_, mean, level) in band(prep, pred).items():
        out = (np.abs(mean) > level) & ((phases != "rest") if c == JOINT else True)
        if not np.any(out):
            continue
        first[c], last[c] = float(t[np.argmax(out)]), float(t[len(out) - 1 - np.argmax(out[::-1])])
        for ph in by_phase:
            if np.any(out & (phases == ph)):
                by_phase[ph].append(c)
    if not first:
        return Mismatch(None, None, None, (), by_phase, ())
    t_start = min(first.values())
    phase = str(phase_of(prep, np.array([t_start]))[0])
    return Mismatch(phase, t_start, max(last.values()), tuple(sorted(first, key=first.get)), by_phase,
                    _shapes(prep, pred))


def vehicle_coms(prep: Prepared, poses: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Each vehicle's CoM (N, 2) from body poses, the replayed q4 and the rest's q6."""
    model = _model(prep, Scenario())
    q4 = prep.joint.values(prep.t)[0]
    q6 = prep.stack.q6_rad
    s1 = predictor.shape(model, ("L1", "L2"), q4)
    s2 = predictor.shape(model, ("L3", "L4"), q6)  # in L3's frame
    p1 = np.column_stack([poses["ab1_x"], poses["ab1_y"]])
    p4 = np.column_stack([poses["ab2_x"], poses["ab2_y"]])
    c1 = p1 - predictor.rotate(poses["ab1_theta"], s1.rel["L1"])
    c2 = p4 - predictor.rotate(poses["ab2_theta"] - q6, s2.rel["L4"])
    return c1, c2


def _shapes(prep: Prepared, pred: dict[str, np.ndarray]) -> tuple[str, ...]:
    """What the residual's form says (system CoM drift, velocity step, joint lag)."""
    t, out = prep.t, []
    model = _model(prep, Scenario())
    m1, m2 = model.vehicle_mass("AB1"), model.vehicle_mass("AB2")
    (o1, o2), (e1, e2) = vehicle_coms(prep, prep.observed), vehicle_coms(prep, pred)
    r1, r2 = o1 - e1, o2 - e2
    coast = t > prep.release_time_s
    tau = t[coast] - prep.release_time_s
    noise = math.hypot(prep.sigma["ab1_x"], prep.sigma["ab2_x"])
    for what, r in (("system CoM", (m1 * r1 + m2 * r2) / (m1 + m2)), ("AB1 - AB2 separation", r1 - r2)):
        for k, axis in enumerate("xy"):
            ok = np.isfinite(r[coast, k])
            if ok.sum() < 10:
                continue
            c2, c1, _ = np.polyfit(tau[ok], r[coast, k][ok], 2)
            end = tau[ok][-1]
            quad, lin = abs(c2) * end**2, abs(c1) * end
            if max(quad, lin) < 10 * noise / math.sqrt(ok.sum()) * 3:
                continue
            kind = "grows quadratically (a force)" if quad > lin else "grows linearly (a velocity step at release)"
            out.append(f"{what} {axis}: the coast gap {kind}, {max(quad, lin) * 1000:.2f} mm by the end")
    if prep.has_joint_channel:
        before = (t > prep.toss_start_s) & (t <= prep.release_time_s)
        r = (prep.observed[JOINT] - pred[JOINT])[before]
        r = r[np.isfinite(r)]
        if r.size and np.max(np.abs(r)) > 5 * _band_sigma(prep, JOINT):
            out.append(f"q4 departs from its command before release by up to "
                       f"{math.degrees(np.max(np.abs(r))):.2f} deg (the joint lags or slows)")
    return tuple(out)


# --------------------------------------------------------------------------- search


def rms(prep: Prepared, pred: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS residual per channel [m or rad]."""
    return {c: float(np.sqrt(np.nanmean((prep.observed[c] - pred[c]) ** 2))) for c in prep.channels}


ON_DEMAND = ("coupling_compliance",)  # slowest to fit (a scan of ringing ODEs): only where AB2's heading asks


def candidates(prep: Prepared) -> tuple[list[Effect], dict[str, str]]:
    """The library's effects that this recording can show (bounds set for its problem), and why
    the others cannot be fitted."""
    out, left_out = [], {}
    for e in LIBRARY:
        if e.name == "servo_slowdown" and prep.joint_source == "q4" and not prep.has_joint_channel:
            left_out[e.label] = ("q4_cmd is not recorded: the measured q4 is replayed as it is, so a slowing "
                                 "joint is already in the prediction and cannot be told from its command")
            continue
        out.append(e.bounded(prep.problem))
    return out, left_out


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """The answer: mismatch, named effects with intervals, RMS before/after, every criterion."""

    prepared: Prepared
    mismatch: Mismatch
    nominal: Fit
    singles: tuple[Fit, ...]
    pairs: tuple[Fit, ...]
    chosen: Fit
    named: tuple[str, ...]
    rms_before: dict[str, float]
    rms_after: dict[str, float]
    verdict: str
    nominal_columns: dict[str, np.ndarray] = field(repr=False)
    refit_columns: dict[str, np.ndarray] = field(repr=False)
    not_fitted: dict[str, str] = field(default_factory=dict)  # candidate -> why it was not fitted
    alternatives: dict[str, float] = field(default_factory=dict)  # single -> its BIC above the named one's

    def delta_bic(self, f: Fit) -> float:
        return f.bic - self.nominal.bic

    def to_json(self) -> dict:
        eff = []
        for label in self.named:
            eff.append({"name": label.split("(")[0], "label": label, "params": self.chosen.values[label],
                        "units": self.chosen.units[label],
                        "ci95": {p: _interval(v) for p, v in self.chosen.ci95[label].items()},
                        "delta_bic": self.delta_bic(self.chosen),
                        "delta_bic_alone": next(self.delta_bic(f) for f in self.singles if f.label == label)})
            if "(" in label:
                eff[-1]["params"] = {"vehicle": label.split("(")[1].rstrip(")"), **eff[-1]["params"]}
        p = self.prepared
        return {
            "recording": p.recording.label,
            "problem": p.problem.name,
            "mismatch": self.mismatch.to_json(),
            "effects": eff,
            "rms_before": self.rms_before,
            "rms_after": self.rms_after,
            "verdict": self.verdict,
            "criterion": {"name": "BIC = chi2 (noise from the rest segment) + k ln N",
                          "significant_if": f"delta_bic < -max({SIGNIFICANT_DBIC:g}, {SIGNIFICANT_PER_SAMPLE:g} N) "
                                            f"and removes "
                                            f"{SIGNIFICANT_FRACTION:.0%} of the nominal excess chi2",
                          "candidates": {f.label: {"delta_bic": self.delta_bic(f), "chi2": f.chi2, "k": f.k}
                                         for f in (self.nominal, *self.singles, *self.pairs)}},
            "fits": {f.label: f.to_json() for f in (self.nominal, *self.singles, *self.pairs)},
            "warnings": list(self.chosen.warnings),
            "estimated": {"toss_start_s": p.toss_start_s, "release_time_s": p.release_time_s,
                          "release_time_from": p.release_source, "joint_replayed_from": p.joint_source,
                          "stack": dataclasses.asdict(p.stack), "noise": p.sigma,
                          "rate_prior_deg_s": math.degrees(p.rate_prior_rad_s)},
            "notes": list(p.notes),
            "not_fitted": self.not_fitted,
            "alternatives": [{"name": label, "delta_bic_vs_named": d} for label, d in self.alternatives.items()],
        }


def significant(better: Fit, base: Fit) -> bool:
    """`better` improves on `base` clearly: BIC lower by a margin and a share of base's excess misfit."""
    excess = max(base.chi2 - base.n, 0.0)
    margin = max(SIGNIFICANT_DBIC, SIGNIFICANT_PER_SAMPLE * base.n)
    return better.bic - base.bic < -margin and base.chi2 - better.chi2 > SIGNIFICANT_FRACTION * excess


def distinct(f: Fit, effect: Effect, sample_s: float) -> bool:
    """The fit tells `effect` apart from its absence: some parameter's 95 % interval excludes
    the parameter's null value, by at least its resolution floor (times: a share of a sample).
    Effects whose absence is no finite value (a spring's stiffness) pass on significance alone."""
    checkable = [p for p in effect.params if p.null is not None]
    if not checkable:
        return True
    ci, values = f.ci95.get(effect.label, {}), f.values.get(effect.label, {})
    for p in checkable:
        lo, hi = ci.get(p.name, (math.nan, math.nan))
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= p.null <= hi:
            continue
        if abs(values[p.name] - p.null) >= p.floor_samples * sample_s:
            return True
    return False


def _forward(prep: Prepared, nominal: Fit, singles: tuple[Fit, ...], effects: list[Effect],
             pairs: dict[str, Fit]) -> Fit:
    """The forward search: the best single where it improves clearly and is told apart from its
    absence, then the best pair with it where that does the same again (nominal: nothing).
    `pairs` collects the pair fits (label -> fit), so that a second search refits none."""
    sample_s = float(np.median(np.diff(prep.t)))
    best = min(singles, key=lambda f: f.bic)
    first = next(e for e in effects if e.label == best.label)
    if not (significant(best, nominal) and distinct(best, first, sample_s)):
        return nominal
    ranked = sorted((f for f in singles if f.label != best.label), key=lambda f: f.bic)
    shortlist = {f.label for f in ranked[:1 if first.name in ON_DEMAND else PAIR_SHORTLIST]}
    shortlist |= {e.label for e in effects if e.name in ON_DEMAND}  # fitted because its signature is left
    tried = []
    for e in effects:
        if e.label in shortlist and e.name != first.name:
            cand = Candidate((first, e))
            if cand.label not in pairs:  # the second, from its own start, added to the first where that ended
                second = _starts(prep, Candidate((e,)))[0]
                pairs[cand.label] = fit(prep, cand, np.concatenate([best.x[:len(first.params)], second]))
            tried.append(pairs[cand.label])
    best_pair = min(tried, key=lambda f: f.bic) if tried else None
    if best_pair is not None and significant(best_pair, best) and all(
            distinct(best_pair, e, sample_s) for e in effects if e.label in best_pair.effects):
        return best_pair
    return best


def diagnose(recording: Recording, problem: Problem) -> Diagnosis:
    """Fit every candidate, search for a pair, and name what improves the fit clearly."""
    prep = prepare(recording, problem)
    nominal = fit(prep, Candidate(()))
    pred0 = predict(prep, Scenario(), nominal.nuisance)
    mismatch = locate(prep, pred0)
    every, not_fitted = candidates(prep)
    effects = [e for e in every if e.name not in ON_DEMAND]
    singles = tuple(fit(prep, Candidate((e,))) for e in effects)
    pairs: dict[str, Fit] = {}
    chosen = _forward(prep, nominal, singles, effects, pairs)
    # The q6 spring shows in AB2's heading: fit it only where the search so far leaves that out of its band.
    left = locate(prep, _prediction(prep, chosen, effects))
    heading = "ab2_theta" in left.by_phase["toss"] + left.by_phase["coast"]
    for e in every:
        if e.name in ON_DEMAND and heading:
            effects.append(e)
            singles = (*singles, fit(prep, Candidate((e,))))
        elif e.name in ON_DEMAND:
            not_fitted[e.label] = (f"AB2's heading stays in its noise band with {chosen.label}: no sign of a "
                                   f"compliant q6")
    if heading:
        chosen = _forward(prep, nominal, singles, effects, pairs)
    final = Candidate(_effects_of(chosen, effects))
    if chosen.effects and not final.rings:
        chosen = profiled(prep, final, chosen)
    pred1 = _prediction(prep, chosen, effects)
    alternatives = _alternatives(singles, chosen)
    return Diagnosis(prep, mismatch, nominal, singles, tuple(pairs.values()), chosen, chosen.effects,
                     rms(prep, pred0), rms(prep, pred1),
                     _verdict(prep, mismatch, nominal, chosen, chosen.effects, alternatives), pred0, pred1,
                     not_fitted, alternatives)


def _alternatives(singles: tuple[Fit, ...], chosen: Fit) -> dict[str, float]:
    """Other single effects whose BIC is within AMBIGUOUS_DBIC of the first named one's: they
    explain the recording about as well (e.g. a short release delay and a release impulse)."""
    if not chosen.effects:
        return {}
    named = next(f for f in singles if f.label == chosen.effects[0])
    return {f.label: f.bic - named.bic for f in sorted(singles, key=lambda f: f.bic)
            if f.label not in chosen.effects and f.bic - named.bic < AMBIGUOUS_DBIC}


def _effects_of(f: Fit, effects: list[Effect]) -> tuple[Effect, ...]:
    return tuple(e for lbl in f.effects for e in effects if e.label == lbl)


def _prediction(prep: Prepared, f: Fit, effects: list[Effect]) -> dict[str, np.ndarray]:
    """The model's columns with a fit's parameters."""
    cand = Candidate(_effects_of(f, effects))
    return predict(prep, cand.scenario(np.array(f.x[:len(cand.params)])), f.nuisance)


def _verdict(prep: Prepared, mismatch: Mismatch, nominal: Fit, chosen: Fit, named: tuple[str, ...],
             alternatives: dict[str, float]) -> str:
    if not named:
        where = "" if mismatch.phase is None else f" (a small mismatch from the {mismatch.phase} at " \
                                                  f"{mismatch.t_start:.2f} s is not explained clearly by any candidate)"
        return f"Nothing significant: the nominal model explains the recording within its noise{where}."
    parts = []
    for label in named:
        vals = ", ".join(f"{p} = {v:.4g} {chosen.units[label][p]}" for p, v in chosen.values[label].items())
        parts.append(f"{label} ({vals})")
    also = "".join(f", though {label} alone explains it almost as well (BIC {d:+.1f})"
                   for label, d in alternatives.items())
    return (f"The recording shows {' and '.join(parts)}: BIC lower by {nominal.bic - chosen.bic:.0f} than the "
            f"nominal model" + (f", mismatch from the {mismatch.phase} at {mismatch.t_start:.2f} s"
                                if mismatch.phase else "") + also + ".")
