"""Prepare a recording for the fits: everything the diagnosis reads off the recording itself.

The toss start (where q4_cmd, else the encoder's q4, leaves its rest value), the rest segment
before it (each channel's noise, the stack's pose and q5, q6), the release time (the header's,
else where the joint reaches the release angle), and the joint motion to replay: with q4, the
command through a fitted linear tracker plus the smoothed remainder; with only q4_cmd, the
command flown through the problem's servo model (under the physics and masses of a search's best,
where the next search asks: `prepare`'s `loaded`). All on the recording's clock.
"""

from __future__ import annotations

import functools
import math
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import least_squares

from hopplan.commands import JointCommand, make_command
from hopplan.diagnose import simulators
from hopplan.diagnose.effects import RELEASE_DELAY, Scenario, Uncertainty
from hopplan.diagnose.glitches import without_glitches
from hopplan.diagnose.replay import PartingRates, Replay, tracking_basis
from hopplan.diagnose.smoothing import gcv_level, gcv_spline
from hopplan.errors import HopplanError, InputError
from hopplan.io.recording import POSE_COLUMNS, Recording, diff_noise, q4_from_poses
from hopplan.model import HopModel, lru
from hopplan.problem import Problem
from hopplan.scenario import Stack

CHANNELS = POSE_COLUMNS
JOINT = "q4"
MIN_REST_S = 0.2
REST_READINGS = 8  # a channel's readings the stack's rest mean needs at least
NOISE_FLOOR = {"m": 2e-5, "rad": 2e-4}
TRACKING_LAGS = 2  # the nominal servo: q4 = cmd + FIR on the command TRACKING_LAGS steps back ...
TRACKING_STEP_S = 0.05  # ... of this length, plus an offset
REMADE_TOLERANCE_DEG = 0.5  # a command remade from the header agrees with the recorded one this well
REMADE_MARGIN_S = 0.05  # the remade command's start within this of the toss start; fitted this far around it
ONSET_STEPS = 8.0  # the onset fit reads the joint until it has moved this many thresholds
POSE_ONSET_Z = 4.0  # q4 from the poses leaves its rest value by this many noise levels at the toss start
POSE_MISFIT_Z = 1.5  # the servo model's q4 within this (RMS, in noise levels) of the poses': its brake is trusted
POSE_SHIFT_S = 0.05  # the toss start is refitted to the whole relative pose within this of the heading's
POSE_RATE_PRIOR_Z = 6.0  # the rate at release of q4 from the poses is uncertain by this many noise levels /s
MIN_PIECE_SAMPLES = 8  # a replay's piece on one side of the separation has at least this many samples
PARTING_OVERLAP_S = 0.1  # ... and its spline takes the other side's samples this close to the separation too
PARTING_RATE_STEP_S = 0.005  # the rate just before a later parting is read every this long after the separation,
PARTING_RATE_WINDOW_S = 0.3  # ... from the samples this long before it,
PARTING_RATE_BLEND_S = 0.03  # ... blended in from the replay's own over this long
TREND_STEP_S = 1e-5  # the trend's rate just before a parting: its backward difference over this
MASS_MODELS = 8  # models of other masses kept (each a fit's mass value, with its caches: all of them grew to GBs)


@dataclass(frozen=True, eq=False)
class Prepared:
    """A recording made ready for fitting (recording clock throughout)."""

    recording: Recording
    model: HopModel
    t: np.ndarray
    observed: dict[str, np.ndarray]  # pose channels and q4 (NaN: dropped)
    sigma: dict[str, float]  # noise per channel (rest segment)
    toss_start_s: float
    release_time_s: float
    release_source: str
    stack: Stack
    joint: Replay  # the joint motion the vehicles are predicted with
    joint_source: str  # "q4" (measured), "q4_cmd" or "q4_pose" (from the bodies' relative pose)
    command: Replay | None  # the q4_cmd column, interpolated
    tracking: np.ndarray | None  # q4 as the command through the fitted linear tracker (nominal servo)
    release_angle_rad: float
    rate_prior_rad_s: float
    notes: tuple[str, ...] = ()
    models: OrderedDict = field(default_factory=OrderedDict, repr=False)  # masses -> HopModel (MASS_MODELS kept)
    rest_t: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)  # the rest samples' times [s]
    scans: dict = field(default_factory=dict, repr=False)  # effect label -> start found by a scan
    stack_terms: dict = field(default_factory=dict, repr=False)  # fit's: samples -> the correction's design; its bound
    stack_columns: dict = field(default_factory=dict, repr=False)  # fit's: channel -> how it moves with that correction

    @property
    def problem(self) -> Problem:
        """The problem the model was built from."""
        return self.model.problem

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
        """The fitted channels: the poses, and q4 where it is measured against a recorded command."""
        return CHANNELS + ((JOINT,) if self.has_joint_channel else ())

    @property
    def has_joint_channel(self) -> bool:
        """q4 is measured and its command recorded: the joint is a channel of its own."""
        return self.joint_source == "q4" and self.command is not None

    @property
    def uncertainty(self) -> Uncertainty:
        """What the nuisances' priors are sized by: the joint's noise and the rate prior."""
        encoder = math.radians(self.problem.servo.encoder_resolution_deg) / math.sqrt(12.0)
        return Uncertainty(self.sigma.get(JOINT, encoder), self.rate_prior_rad_s)

    def model_for(self, masses_kg: tuple[tuple[str, float], ...]) -> HopModel:
        """The model with these (link, mass) overrides, kept for the MASS_MODELS sets used last (it
        keeps its caches: a fit's evaluations share one mass, its finite differences one more)."""

        def make() -> HopModel:
            model = self.model
            for link, kg in masses_kg:
                model = model.with_mass(link, kg)
            return model

        return lru(self.models, masses_kg, make, MASS_MODELS)


def prepare(recording: Recording, model: HopModel, loaded: tuple[str, Scenario] | None = None) -> Prepared:
    """Toss start, rest-segment stack and noise, release time, and the joint to replay (the poses'
    motion-capture glitches left out first: `glitches`). `loaded` (a label and its scenario): where
    only q4_cmd is recorded, the servo is flown under that scenario's physics and masses (the load
    the joint meets) instead of the problem's."""
    rec, notes = without_glitches(recording, NOISE_FLOOR)
    t = rec.t
    res = math.radians(model.problem.servo.encoder_resolution_deg)
    if not (rec.has("q4") or rec.has("q4_cmd")):
        return _from_poses(rec, model, notes)
    command, t0 = _command_and_start(rec, res)
    observed = {c: rec.columns[c] for c in CHANNELS}
    if rec.has("q4"):
        observed[JOINT] = rec.columns["q4"]
    sigma, at_start, rest_t = _rest_segment(t, observed, t0, res, notes)
    t_rel, rel_source = _release(rec, command, t0)
    if rec.has("q4"):
        parting = t_rel + model.problem.gripper.latency_s  # the vehicles part (a release delay aside)
        held = _held(t, rec.columns["q4"], command, rec.start_angle_rad, t0, res)
        joint, tracking = _measured_joint(t, held, command, t0, parting)
        stack = _stack(model, at_start, float(joint.values(np.array([t0]))[0][0]), sigma, t0 - t[0])
        sigma[JOINT] = _motion_noise(t, rec.columns["q4"], joint, t0, sigma[JOINT], notes)
        source = "q4"
    else:
        tracking = None
        stack = _stack(model, at_start, float(command.values(np.array([t0]))[0][0]), sigma, t0 - t[0])
        joint, source = _servo_joint(model, rec, command, stack, t0, t_rel, notes, loaded), "q4_cmd"
    # The rate a replay gives at release is uncertain by about the encoder noise over ~0.1 s.
    rate_prior = (sigma.get(JOINT, res) * 6.0 if rec.has("q4")
                  else 0.1 * abs(joint.values(np.array([t_rel]))[1][0]))
    return Prepared(rec, model, t, observed, sigma, t0, t_rel, rel_source, stack, joint, source, command,
                    tracking, rec.release_angle_rad, max(rate_prior, 1e-4), tuple(notes), rest_t=rest_t)


def _from_poses(rec: Recording, model: HopModel, notes: list[str]) -> Prepared:
    """A recording with poses only (a motion-capture lab): q4 reconstructed from the bodies' relative
    pose while both grip the handrail, so up to the release only (the header's release time says
    where that ends).

    The heading difference (the `q4_pose` column, else `recording.q4_from_poses`) is as noisy as
    two headings, too noisy to give the joint's state at release itself, so the command is remade
    (Ruckig, the header's angles) with the release rate and start that fit the whole relative pose
    best over the toss (`_pose_refit`), and flown through the problem's servo model (as `_servo_joint`
    does with a recorded q4_cmd). After the release AB1's arm is not observed: it is taken to brake
    as commanded through the servo model where that model's q4 is within POSE_MISFIT_Z noise levels
    of the heading difference over the toss; else AB1's channels are left out of the fit from the
    release on (AB2, free of the arm, is fitted throughout). `notes`: those so far, added to."""
    t, t_rel = rec.t, rec.release_time_s
    if t_rel is None:
        raise InputError(f"{rec.label}: neither q4 nor q4_cmd is recorded, and without the header's release_time "
                         "the bodies' headings (q4 while both grip) cannot be told from their coast")
    if rec.has("q4_pose"):
        q, how = np.where(t <= t_rel, rec.columns["q4_pose"], np.nan), "its q4_pose column"
    else:
        q, _ = q4_from_poses(t, rec.columns["ab1_theta"], rec.columns["ab2_theta"], rec.start_angle_rad, t_rel)
        how = "ab2_theta - ab1_theta"
    noise_q = diff_noise(q)
    rate, t0 = _heading_fit(model.problem, rec, q, _toss_start(t, q, POSE_ONSET_Z * noise_q))
    observed = {c: rec.columns[c] for c in CHANNELS}
    sigma, at_start, rest_t = _rest_segment(t, observed, t0, 0.0, notes)
    stack = _stack(model, at_start, rec.start_angle_rad, sigma, t0 - t[0])
    command, t0, tied = _pose_refit(model, rec, stack, rate, observed, sigma, t0)
    times = np.concatenate([[0.0], t[t > t0] - t0])
    flown = simulators.fly(model, command, stack=stack, release_time_s=t_rel - t0, times=times).columns["q4"]
    joint = Replay.from_samples(times + t0, flown, lam=1e-12)
    toss = np.isfinite(q) & (t > t0)
    misfit = float(np.sqrt(np.mean((q[toss] - joint.values(t[toss])[0]) ** 2)))
    notes.append(f"q4 is not recorded: reconstructed from the bodies' relative pose ({how}; q5 and q6 held, as a "
                 "rigid grasp holds them) up to the release, and replayed as the command remade from the header's "
                 f"angles at the release rate and start that fit the poses "
                 f"({math.degrees(abs(command.release_rate_rad_s)):.4g} deg/s) through the "
                 f"{model.problem.servo.model} servo model (RMS {math.degrees(misfit):.3g} deg from the heading "
                 f"difference, its noise {math.degrees(noise_q):.3g} deg)")
    if tied and misfit <= POSE_MISFIT_Z * noise_q:
        notes.append("after the release AB1's arm is not observed: it is taken to brake as commanded, through the "
                     "servo model that the toss has checked")
    else:
        observed = {c: np.where(t > t_rel, np.nan, x) if c.startswith("ab1") else x for c, x in observed.items()}
        why = (f"the servo model's q4 is {misfit / noise_q:.1f} noise levels from the heading difference over the "
               f"toss (more than {POSE_MISFIT_Z:g})" if tied else "the heading difference does not start the toss "
               "where a hopplan command released at the header's release_time starts it (the start is fitted)")
        notes.append(f"{why}: the lab's servo or command is not the model's, so its brake after the release is not "
                     f"trusted either, and AB1's channels are not fitted after {t_rel:.3f} s (its arm is not "
                     "observed then)")
    return Prepared(rec, model, t, observed, sigma, t0, t_rel, "header", stack, joint, "q4_pose", None, None,
                    rec.release_angle_rad, max(POSE_RATE_PRIOR_Z * noise_q, 1e-4), tuple(notes), rest_t=rest_t)


def _heading_fit(problem: Problem, rec: Recording, q: np.ndarray, t_guess: float) -> tuple[float, float]:
    """The release rate [rad/s] and start [s] of the command from the header's angles that fit the
    heading difference `q` best up to the release (the command tracked exactly), from the onset
    `t_guess` and the rate over the last 0.3 s."""
    t, t_rel, top = rec.t, rec.release_time_s, problem.command.max_velocity_rad_s
    ok = np.isfinite(q) & (t > t_guess - 0.5)
    tt, qq = t[ok], q[ok]
    late = tt > max(t_guess, t_rel - 0.3)
    if not t_guess < t_rel or late.sum() < 3:
        raise InputError(f"{rec.label}: the bodies' relative heading does not move before the release "
                         f"({t_rel:g} s): no toss to reconstruct q4 from")
    guess = min(max(abs(np.polyfit(tt[late], qq[late], 1)[0]), 1e-3 * top), top)

    def res(x: np.ndarray) -> np.ndarray:
        cmd = make_command(problem, rec.start_angle_rad, rec.release_angle_rad, x[0])
        return np.array([cmd.at(v - x[1])[0] for v in tt]) - qq

    try:
        sol = least_squares(res, [guess, t_guess], x_scale=[0.1 * top, 0.05],
                            bounds=([1e-3 * top, t_guess - 0.5], [top, t_rel]))
    except HopplanError as exc:
        raise InputError(f"{rec.label}: q4 is not recorded, and no command from the header's angles can be "
                         f"remade to fit the bodies' relative heading ({exc})") from None
    return float(sol.x[0]), float(sol.x[1])


def _pose_refit(model: HopModel, rec: Recording, stack: Stack, rate: float, observed: dict[str, np.ndarray],
                sigma: dict[str, float], t0: float) -> tuple[JointCommand, float, bool]:
    """The command from the header's angles, and its start [s], that fit the bodies' relative pose best
    up to the release (AB2's CoM and heading in AB1's body frame: the stack's kinematics at q4, q5
    and q6, whatever forces act on it), from the heading fit's `rate` and start `t0`.

    The heading difference alone leaves the start a few ms off, and so q4 at the release a few
    hundredths of a degree: enough to bend AB2's coast by more than its noise. So the start is tied
    to the release as hopplan's commands are flown (the command reaches the release angle [gripper]
    latency_s after the header's release_time), the servo's tracking error taken from one flight of
    the command, and the rate refitted to the whole relative pose. Where the heading puts the start
    further than POSE_SHIFT_S from that tie, the command was not flown so: the start is refitted
    with the rate instead. Returns the command, its start and whether the start is tied."""
    t, t_rel, problem = rec.t, rec.release_time_s, model.problem
    top, latency = problem.command.max_velocity_rad_s, problem.gripper.latency_s
    before = t <= t_rel
    ok = before & np.isfinite(observed["ab1_theta"])  # AB1's heading turns smoothly: smoothed, its noise
    th1 = gcv_spline(t[ok], observed["ab1_theta"][ok])(t[before])  # no longer swings AB2's offset
    d = np.column_stack([observed["ab2_x"][before] - observed["ab1_x"][before],
                         observed["ab2_y"][before] - observed["ab1_y"][before]])
    c, s = np.cos(th1), np.sin(th1)
    rel = np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])  # in AB1's body frame
    heading = observed["ab2_theta"][before] - th1
    sig_p, sig_th = math.hypot(sigma["ab1_x"], sigma["ab2_x"]), sigma["ab2_theta"]
    grid = np.arange(0.0, t_rel - t0 + 1.0, 0.0025)

    def remade(x: float) -> JointCommand:
        return make_command(problem, rec.start_angle_rad, rec.release_angle_rad, min(max(x, 1e-3 * top), top))

    def tied(cmd: JointCommand) -> float:
        return t_rel + latency - cmd.release_time_s

    first = remade(rate)  # the heading fit made it already
    lag = (simulators.fly(model, first, stack=stack, release_time_s=t_rel - t0, times=grid).columns["q4"]
           - np.array([first.at(x)[0] for x in grid]))

    def res(x: np.ndarray) -> np.ndarray:
        """The relative pose's residuals at the rate x[0] and the start x[1] (else tied)."""
        cmd = remade(x[0])
        q4 = np.interp(t[before] - (x[1] if len(x) > 1 else tied(cmd)), grid,
                       np.array([cmd.at(v)[0] for v in grid]) + lag)
        offset, angle = simulators.body_offset(model, q4, stack.q5_rad, stack.q6_rad)
        r = np.concatenate([((rel - offset) / sig_p).ravel(), (heading - angle) / sig_th])
        return np.where(np.isfinite(r), r, 0.0)

    try:
        if abs(tied(first) - t0) <= POSE_SHIFT_S:
            sol = least_squares(res, [rate], x_scale=[0.01 * rate], bounds=([1e-3 * top], [top]))
            command = remade(float(sol.x[0]))
            return command, tied(command), True
        sol = least_squares(res, [rate, t0], x_scale=[0.01 * rate, 0.005],
                            bounds=([1e-3 * top, t0 - POSE_SHIFT_S], [top, t0 + POSE_SHIFT_S]))
        return remade(float(sol.x[0])), float(sol.x[1]), False
    except HopplanError as exc:
        raise InputError(f"{rec.label}: q4 is not recorded, and no command from the header's angles can be "
                         f"remade to fit the bodies' relative pose ({exc})") from None


def _command_and_start(rec: Recording, encoder_rad: float) -> tuple[Replay | None, float]:
    """The q4_cmd column as a replay (None where not recorded), and the toss start [s]."""
    t = rec.t
    if not rec.has("q4_cmd"):
        return None, _toss_start(t, rec.columns["q4"], 1.5 * encoder_rad)
    qc = rec.columns["q4_cmd"]
    ok = np.isfinite(qc)
    command = Replay.from_samples(t[ok], qc[ok])  # GCV: exact where the stamps are, smooth where they jitter
    return command, _toss_start(t, qc, 1e-7)


def _rest_segment(t: np.ndarray, observed: dict[str, np.ndarray], t0: float, encoder_rad: float,
                  notes: list[str]) -> tuple[dict[str, float], dict[str, float], np.ndarray]:
    """Each channel's noise and its mean over the rest segment before the toss (from second
    differences and the first samples where that is short), and the rest samples' times."""
    rest = t < t0 - 0.05
    long_rest = np.sum(rest) >= MIN_REST_S * 100
    if not long_rest:
        notes.append(f"rest segment before the toss is short ({np.sum(rest)} samples): the noise level "
                     f"comes from second differences and the stack from the first samples")
        # the first samples that hold REST_READINGS readings of every channel (a dropped cell among them)
        first = [np.flatnonzero(np.isfinite(x))[REST_READINGS - 1:REST_READINGS] for x in observed.values()]
        rest = np.arange(t.size) <= max([np.sum(rest) - 1, *(int(k[0]) for k in first if k.size)])
    sigma: dict[str, float] = {}
    at_start: dict[str, float] = {}
    for c, x in observed.items():
        unit = "rad" if c.endswith("theta") or c == JOINT else "m"
        at_start[c], s, drift = _rest_fit(x[rest], t[rest])
        if not long_rest or not math.isfinite(s):
            s = diff_noise(x)
        floor = encoder_rad / math.sqrt(12.0) if c == JOINT else NOISE_FLOOR[unit]
        sigma[c] = max(s, floor)
        if c != JOINT and long_rest and drift > 10.0 * sigma[c] / math.sqrt(np.sum(rest)):
            notes.append(f"{c} drifts by {drift * (1e3 if unit == 'm' else math.degrees(1.0)):.3g} "
                         f"{'mm' if unit == 'm' else 'deg'} during the rest segment: something moves the "
                         f"stack before the toss (the model has it still at the recording's first sample, "
                         f"then moved by the fitted field only)")
    return sigma, at_start, t[rest]


def _release(rec: Recording, command: Replay | None, t0: float) -> tuple[float, str]:
    """The release time [s] and where it comes from: the header, else the joint's crossing."""
    t = rec.t
    if rec.release_time_s is not None:
        t_rel, source = rec.release_time_s, "header"
    else:
        rough = command if command is not None else Replay.from_samples(t, rec.columns["q4"])
        t_rel = _crossing(rough, t, t0, rec.release_angle_rad, rec.start_angle_rad)
        source = f"{'q4_cmd' if command is not None else 'q4'} reaches the release angle"
    if not t0 < t_rel < t[-1]:
        raise InputError(f"{rec.label}: release_time {t_rel:g} s is not between the toss start "
                         f"({t0:.3f} s) and the last sample ({t[-1]:g} s)")
    return t_rel, source


def _held(t: np.ndarray, q4: np.ndarray, command: Replay | None, start_rad: float, t0: float,
          encoder_rad: float) -> np.ndarray:
    """The encoder's q4 with each still reading (one equal to a neighbour's) taken where the joint is
    expected, as far as the reading's quantisation cell (+-half a step) allows: with a command, at
    the command through the linear tracker less the tracker's constant (which the long still
    stretches' levels set; fitted to the moving samples alone, it takes up the servo's misfit and
    put a MuJoCo rest 0.5 mrad off); without one, in the rest at the header's start angle.

    A joint that moves less than a step between samples reads one level for a while: the reading is
    off the joint by a fixed amount of up to half a step, not by noise that averages out. Replayed
    as read, the joint starts the toss up to half a step away and keeps that offset over the first
    tenth of a second, where it moves slowest: a lag of the joint against the poses. On a MuJoCo
    nominal run (62.5 Hz, mocap noise 0.02 mm) the rest read 0.42 mrad off and a time offset was
    fitted at -0.59 ms (0 with q4 exact); the MuJoCo studies' ten time offsets (12-97 ms) came out
    0.3-3.7 ms below the truth, 9 of 10."""
    ok = np.flatnonzero(np.isfinite(q4))
    same = np.diff(q4[ok]) == 0.0
    still = np.zeros(q4.size, dtype=bool)
    still[ok] = np.r_[same, False] | np.r_[False, same]
    if command is not None:
        expected = _tracker(t, q4, command, np.isfinite(q4), offset=False)(t)
    else:
        expected = np.where(t < t0, start_rad, q4)
    out = q4.copy()
    out[still] = np.clip(expected[still], q4[still] - 0.5 * encoder_rad, q4[still] + 0.5 * encoder_rad)
    return out


def _measured_joint(t: np.ndarray, q4: np.ndarray, command: Replay | None, start_s: float,
                    parting_s: float) -> tuple[Replay, np.ndarray | None]:
    """The measured joint to replay, and its nominal prediction from the command (None without one);
    smoothed on each side of the separation at `parting_s` [s] apart (`_parted`; the toss starts at
    `start_s`)."""
    if command is not None:
        return _track(t, q4, command, start_s, parting_s)
    return _parted(t, q4, start_s, parting_s, np.zeros_like), None


def _motion_noise(t: np.ndarray, q4: np.ndarray, joint: Replay, t0: float, at_rest: float,
                  notes: list[str]) -> float:
    """The joint's noise: the rest shows the encoder still; in motion its timing's jitter shows too."""
    in_motion = diff_noise(q4[t > t0] - joint.values(t[t > t0])[0])
    if in_motion > 1.5 * at_rest:
        notes.append(f"q4 is noisier in motion ({math.degrees(in_motion):.3g} deg) than at rest "
                     f"({math.degrees(at_rest):.3g} deg): its samples' timing jitters; the larger is used")
    return max(at_rest, in_motion)


def _rest_fit(x: np.ndarray, t: np.ndarray) -> tuple[float, float, float]:
    """The rest segment: (mean, noise about a quadratic, drift of that quadratic over the segment).

    The mean is the stack's pose where it is still; a field moves it during the rest, which the
    fits take back out of the mean (`fit._at_rest_start`). A still stack drifts within the noise; one that
    a force moves shows its drift, which the diagnosis reports."""
    ok = np.isfinite(x)
    if ok.sum() < REST_READINGS:
        return math.nan, math.nan, 0.0
    tm = t[ok].mean()
    coef = np.polyfit(t[ok] - tm, x[ok], 2)
    fit = np.polyval(coef, t[ok] - tm)
    return float(np.mean(x[ok])), float(np.std(x[ok] - fit, ddof=3)), float(abs(fit[-1] - fit[0]))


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


def _parted(t: np.ndarray, x: np.ndarray, start_s: float, parting_s: float,
            trend: Callable[[np.ndarray], np.ndarray]) -> Replay:
    """The samples x (NaN: dropped) smoothed on each side of the separation at `parting_s` [s] apart,
    plus `trend` (a function of time), as a replay of two pieces that meet there, with the rates just
    before later partings (`_parting_rates`; the toss starts at `start_s`).

    At separation AB1's arm loses AB2's load and the servo drives it alone: the joint's rate kinks
    and a fast transient follows, which the samples do not resolve. One smoothing spline across
    both sides has one smoothing for both, and generalised cross-validation takes that transient
    for noise and smooths the toss with it: a q6 spring's 0.4 deg ringing of q4 in the toss
    (MuJoCo, 52 Hz, q4 exact) was smoothed to a line, and the spring's k came out 23 % low (at
    250 Hz: -0.03 %). Each side's spline also takes the samples within PARTING_OVERLAP_S beyond the
    parting, so that its free end (a smoothing spline's is straight) lies outside what it gives:
    the vehicles part later than `parting_s` where the release is late, and free ends at the parting
    put the joint's rate there off (an own-simulator recording's tilt came out 13 % off; with 30 ms of
    overlap a slowing servo's bench recording was left unexplained, with 0.1 s named as before). A side with
    fewer than MIN_PIECE_SAMPLES samples is not parted off (nor are later partings read)."""
    ok = np.isfinite(x)
    before, after = t <= parting_s, t > parting_s
    if min(np.sum(ok & before), np.sum(ok & after)) < MIN_PIECE_SAMPLES:
        sp = gcv_spline(t[ok], x[ok])
        return Replay.from_pieces([(t, trend(t) + sp(t))], [])
    pieces = []
    for fitted, ends in ((t <= parting_s + PARTING_OVERLAP_S, np.append(t[before], parting_s)),
                         (t > parting_s - PARTING_OVERLAP_S, np.insert(t[after], 0, parting_s))):
        sp = gcv_spline(t[ok & fitted], x[ok & fitted])
        ts = np.unique(ends)
        pieces.append((ts, trend(ts) + sp(ts)))
    replay = Replay.from_pieces(pieces, [parting_s])
    return replace(replay, parting=_parting_rates(t[ok], x[ok], start_s, parting_s, trend, replay))


def _parting_rates(t: np.ndarray, x: np.ndarray, start_s: float, parting_s: float,
                   trend: Callable[[np.ndarray], np.ndarray], replay: Replay) -> PartingRates | None:
    """The joint's rate just before a parting after `parting_s`, up to the release delay's bound, as
    a correction to `replay`'s rate there (`PartingRates`): every PARTING_RATE_STEP_S, the samples x
    within PARTING_RATE_WINDOW_S before the parting smoothed at the level generalised
    cross-validation picks for the toss's samples before `parting_s`, its rate at the parting plus
    the trend's just before, less the replay's; those corrections smoothed over the parting time
    (generalised cross-validation), blended in over PARTING_RATE_BLEND_S after `parting_s`, where the
    replay's own is the better reading (on three MuJoCo flights without a delay 0.008 rad/s RMS off at
    the break, the samples before it 0.015). Each reading jumps by up to 0.06 rad/s as a sample enters
    its window (an encoder step over a 57 Hz sample's interval), a comb of local minima to a release
    delay's fit (a subtle 38 ms delay stuck at 25 ms): hence the smoothing. None where fewer than
    MIN_PIECE_SAMPLES partings have MIN_PIECE_SAMPLES samples before them (the replay's rate stands)."""
    toss = (t > start_s) & (t <= parting_s)
    lam = gcv_level(t[toss], x[toss], np.ones(int(toss.sum())))
    at = parting_s + np.arange(0.0, RELEASE_DELAY.params[0].hi + PARTING_RATE_STEP_S / 2, PARTING_RATE_STEP_S)
    spans = [(ts, (t <= ts) & (t > max(start_s, ts - PARTING_RATE_WINDOW_S))) for ts in at]
    spans = [(ts, near) for ts, near in spans if near.sum() >= MIN_PIECE_SAMPLES]
    if len(spans) < MIN_PIECE_SAMPLES:
        return None
    ts = np.array([p for p, _ in spans])
    before = np.array([make_smoothing_spline(t[near], x[near], lam=lam)(p, 1) for p, near in spans])
    drift = (trend(ts) - trend(ts - TREND_STEP_S)) / TREND_STEP_S
    return PartingRates(parting_s, float(ts[-1]), PARTING_RATE_BLEND_S,
                        gcv_spline(ts, before + drift - replay.values(ts)[1]))


def remade_command(model: HopModel, rec: Recording, command: Replay, t0: float, t_rel: float) -> JointCommand | str:
    """The recorded command (toss start t0, release t_rel [s]) remade with Ruckig from the header's
    angles, its rate and start fitted to the recorded column (least squares; the command's clock is
    t0's: its `lead_s` is the fitted start less t0), or why it cannot be: Ruckig refuses, or the
    remade command differs from the recorded one by more than REMADE_TOLERANCE_DEG somewhere.

    Read at one instant from the smoothed column, the rate was off by up to 1.3 % where the stamps
    jitter (MuJoCo recordings at 80-100 Hz, 0.7 ms of jitter), and the joint flown from it drifted
    0.19 deg from the engine's by the release: a time offset or an impulse for the poses to explain.
    """
    t, qc, problem = rec.t, rec.columns["q4_cmd"], model.problem
    top = problem.command.max_velocity_rad_s

    def remade(x: np.ndarray) -> JointCommand:
        """The command at the rate x[0] [rad/s] starting x[1] [s] after t0."""
        cmd = make_command(problem, rec.start_angle_rad, rec.release_angle_rad, min(max(x[0], 1e-3 * top), top))
        return replace(cmd, lead_s=float(x[1]))

    def res(x: np.ndarray) -> np.ndarray:
        cmd = remade(x)
        return np.array([cmd.at(v)[0] for v in t[use] - t0]) - qc[use]

    x0 = np.array([abs(float(command.values(np.array([t_rel]))[1][0])), 0.0])  # the smoothed column's rate
    try:
        use = np.isfinite(qc) & (t > t0 - REMADE_MARGIN_S) & (t < t0 + remade(x0).end_time_s + REMADE_MARGIN_S)
        sol = least_squares(res, x0, x_scale=[0.01 * x0[0], 1e-3],
                            bounds=([1e-3 * top, -REMADE_MARGIN_S], [top, REMADE_MARGIN_S]))
        cmd = remade(sol.x)
    except HopplanError as exc:
        return f"the command cannot be remade ({exc})"
    after = t > t0
    if np.nanmax(np.abs(np.array([cmd.at(v)[0] for v in t[after] - t0]) - qc[after])) > \
            math.radians(REMADE_TOLERANCE_DEG):
        return "the remade command differs from it"
    return cmd


def _servo_joint(model: HopModel, rec: Recording, command: Replay, stack: Stack, t0: float, t_rel: float,
                 notes: list[str], loaded: tuple[str, Scenario] | None = None) -> Replay:
    """Without a measured joint: q4 from the command through the problem's servo model (simulate),
    under the scenario of `loaded` (its label, for the note) where given.

    The command is remade (`remade_command`); where it cannot be, the command itself is replayed.
    """
    cmd = remade_command(model, rec, command, t0, t_rel)
    if isinstance(cmd, str):
        notes.append(f"q4 replayed from q4_cmd as if tracked exactly: {cmd}")
        return command
    t = rec.t
    times = np.concatenate([[0.0], t[t > t0] - t0])
    label, scenario = loaded or ("", Scenario())
    hop = simulators.fly(scenario.model(model), cmd, stack=stack, physics=scenario.physics,
                         release_time_s=t_rel - t0, times=times)
    notes.append(f"q4 is not recorded: predicted from q4_cmd through the {hop.servo} servo model"
                 + (f", flown under {label} (a search's best: the load the servo meets)" if label else ""))
    return Replay.from_samples(times + t0, hop.columns["q4"], lam=1e-12)


def _track(t: np.ndarray, q4: np.ndarray, command: Replay, start_s: float,
           parting_s: float) -> tuple[Replay, np.ndarray]:
    """The joint as its command through a fitted linear tracker plus the remainder smoothed on each
    side of the separation at `parting_s` (`_parted`); returns the replay and the tracker's q4 (the
    joint channel's nominal prediction)."""

    tracker = _tracker(t, q4, command, np.isfinite(q4))
    tracked = tracker(t)
    return _parted(t, q4 - tracked, start_s, parting_s, tracker), tracked


def _tracker(t: np.ndarray, q4: np.ndarray, command: Replay, use: np.ndarray,
             offset: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """q4 as the command through a linear tracker fitted to the samples `use`: a function of time
    (with offset=False, less the fitted constant)."""

    def cmd(x: np.ndarray) -> np.ndarray:
        return command.values(x)[0]

    coef, *_ = np.linalg.lstsq(tracking_basis(cmd, t[use], TRACKING_LAGS, TRACKING_STEP_S),
                               (q4 - cmd(t))[use], rcond=None)

    if not offset:
        coef[-1] = 0.0

    def tracker(x: np.ndarray) -> np.ndarray:
        return cmd(x) + tracking_basis(cmd, x, TRACKING_LAGS, TRACKING_STEP_S) @ coef

    return tracker


def _crossing(joint: Replay, t: np.ndarray, t0: float, angle: float, start: float) -> float:
    """The first time [s] after t0 at which the joint reaches `angle` from `start`."""
    tt = np.arange(t0, t[-1], 0.001)
    q, _ = joint.values(tt)
    sign = 1.0 if angle >= start else -1.0
    k = np.flatnonzero(sign * (q - angle) >= 0)
    if k.size == 0:
        raise InputError("the joint never reaches the release angle and the header has no release_time")
    return float(tt[k[0]])


def _stack(model: HopModel, m: dict[str, float], q4: float, sigma: dict[str, float], rest_s: float) -> Stack:
    """The stack where its rest begins, `rest_s` before the toss: AB1's pose and q5, q6 fitted to
    both bodies' rest means together, each weighted by its channel's noise (q4 is the joint's).

    AB1's heading is not taken as measured: at 0.003-0.01 rad of heading noise its rest mean is
    off by up to ~1.5e-3 rad, which swings AB2 (0.56 m away) by ~0.4 mm, more than AB2's own mean
    is off, and no q5, q6 can take that back where the chain is straight (at q4 = 90 deg every
    joint moves AB2 along AB1's x only). The rigid stack's six rest means tell its heading to the
    bodies' relative position (MuJoCo seed 7600 had AB2's y 0.8 noise levels off its rest mean,
    and that offset on through the toss and the coast)."""

    def res(x: np.ndarray) -> np.ndarray:
        p, angle = simulators.body_offset(model, q4, x[3], x[4])
        c, s = math.cos(x[2]), math.sin(x[2])
        pose = {"ab1_x": x[0], "ab1_y": x[1], "ab1_theta": x[2], "ab2_x": x[0] + c * p[0] - s * p[1],
                "ab2_y": x[1] + s * p[0] + c * p[1], "ab2_theta": x[2] + angle}
        return np.array([(v - m[k]) / sigma[k] for k, v in pose.items()])

    x0 = np.array([m["ab1_x"], m["ab1_y"], m["ab1_theta"], model.problem.joints.q5.initial,
                   model.problem.joints.q6.initial])
    sol = least_squares(res, x0)
    x1, y1, th1, q5, q6 = (float(v) for v in sol.x)
    return Stack(x1, y1, th1, q4, q5, q6, max(rest_s, 0.0))
