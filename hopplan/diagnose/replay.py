"""Replay a recorded joint: a smooth q4(t) from encoder samples, usable as a simulate Profile.

The encoder is quantised (0.088 deg) and sampled at 100 Hz. Where the command is
recorded too, the joint is estimated as the command through a fitted linear
tracking filter (`tracking_basis`: FIR on the command's recent history, one filter
for the whole recording) plus the residual smoothed on each side of the separation
(`prepare._parted`), so the quantisation averages out over the toss while whatever
the filter cannot follow still comes from the measurement. Smoothing is a penalised cubic spline
(scipy's make_smoothing_spline, smoothing chosen by generalised cross-validation: `smoothing.gcv_spline`).
Outside the samples the joint holds its first or last value. Where the vehicles part after the
separation the replay is smoothed apart at, the rate their momenta are taken at is read from the
samples before that parting (`PartingRates`).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, make_interp_spline, make_smoothing_spline

from hopplan.diagnose.smoothing import gcv_spline


@dataclass(frozen=True, eq=False)
class PiecewiseSpline:
    """Interpolating cubic splines on consecutive time pieces, called like a BSpline: f(t, nu)."""

    pieces: list
    breaks: list[float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "splines", [make_interp_spline(t, q, k=3) for t, q in self.pieces])

    def __call__(self, t: np.ndarray, nu: int = 0) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        idx = np.searchsorted(np.asarray(self.breaks), t, side="right")
        out = np.empty(t.shape)
        for k, sp in enumerate(self.splines):
            m = idx == k
            if np.any(m):
                out[m] = sp(t[m], nu)
        return out


def tracking_basis(command: BSpline, t: np.ndarray, lags: int, step_s: float) -> np.ndarray:
    """Columns cmd(t - k step) - cmd(t), k = 1..lags, and 1: a linear tracker's error terms."""
    c0 = command(t)
    cols = [command(t - k * step_s) - c0 for k in range(1, lags + 1)]
    return np.column_stack([*cols, np.ones_like(t)])


@dataclass(frozen=True, eq=False)
class PartingRates:
    """The joint's rate just before the vehicles part, for partings after the replay's break (at
    `start_s`, the replay's clock), as a correction to the replay's rate there: `spline` of the
    parting time, up to `end_s` (held beyond), blended in from 0 over `blend_s` after the break
    (smoothly: a fit's finite differences in the parting see no kink).

    Where the vehicles part late (a release delay), the unloaded arm's rate jumps within a few
    milliseconds (MuJoCo: 0.08 rad/s in 2 ms), after the break: the replay smooths across it, and
    its rate just before the parting was 0.005-0.047 rad/s above the engine's on 14 MuJoCo flights
    (+0.026 on average; the rate nuisance's prior is 0.003), the delays up to 11 % short."""

    start_s: float
    end_s: float
    blend_s: float
    spline: BSpline

    def at(self, t: float) -> float:
        """The correction [rad/s] for a parting at t [s]."""
        u = (t - self.start_s) / self.blend_s
        if u <= 0.0:
            return 0.0
        weight = 1.0 if u >= 1.0 else u * u * (3.0 - 2.0 * u)
        return weight * float(self.spline(min(t, self.end_s)))


@dataclass(frozen=True, eq=False)
class Replay:
    """q4 on a shifted clock: value at time t is the spline at t + shift_s."""

    spline: BSpline
    t_first: float
    t_last: float
    shift_s: float = 0.0
    parting: PartingRates | None = None
    cache: OrderedDict = field(default_factory=OrderedDict, repr=False)  # hopplan.predict memoises values here

    @classmethod
    def from_samples(cls, t: np.ndarray, q: np.ndarray, *, shift_s: float = 0.0,
                     lam: float | None = None) -> Replay:
        """Smooth samples (t [s], q [rad]); NaN samples are dropped."""
        ok = np.isfinite(q) & np.isfinite(t)
        t, q = np.asarray(t, dtype=float)[ok], np.asarray(q, dtype=float)[ok]
        spline = gcv_spline(t, q) if lam is None else make_smoothing_spline(t, q, lam=lam)
        return cls(spline, float(t[0]), float(t[-1]), shift_s)

    @classmethod
    def from_pieces(cls, pieces: list[tuple[np.ndarray, np.ndarray]], breaks: list[float]) -> Replay:
        """One Replay from interpolated pieces joined at `breaks` (a kink or a step is kept there)."""
        return cls(PiecewiseSpline(pieces, breaks), float(pieces[0][0][0]), float(pieces[-1][0][-1]))

    def shifted(self, shift_s: float) -> Replay:
        """The same joint read `shift_s` later (value at t is this one's at t + shift_s)."""
        return Replay(self.spline, self.t_first, self.t_last, self.shift_s + shift_s, self.parting)

    def parting_correction(self, t: float) -> float:
        """What to add [rad/s] to the replay's rate for the joint's just before the vehicles part at
        time t [s] (`PartingRates`; 0 without them)."""
        return 0.0 if self.parting is None else self.parting.at(t + self.shift_s)

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Angle [rad] and rate [rad/s] at times t [s] (arrays)."""
        tt = np.asarray(t, dtype=float) + self.shift_s
        inside = (tt >= self.t_first) & (tt <= self.t_last)
        tc = np.clip(tt, self.t_first, self.t_last)
        return self.spline(tc), np.where(inside, self.spline(tc, 1), 0.0)

    def at(self, t: float) -> tuple[float, float, float]:
        """Angle [rad], rate [rad/s] and acceleration [rad/s^2] at time t [s] (simulate's Profile)."""
        tt = t + self.shift_s
        if not self.t_first <= tt <= self.t_last:
            return float(self.spline(np.clip(tt, self.t_first, self.t_last))), 0.0, 0.0
        return float(self.spline(tt)), float(self.spline(tt, 1)), float(self.spline(tt, 2))
