"""Two robots, two clocks: AB2's offset from AB1's, from the rigid stack before the release.

While both grippers hold the handrail, AB2's body and both arms turn rigidly about AB1's
proximal joint by q4; AB1's pose and q4 share AB1's clock, so AB2's stamps are shifted
until its pose fits that motion best (`clock_offset`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from hopplan.io.importers.tracks import PoseTrack, Series, body_axes
from hopplan.io.recording import diff_noise
from hopplan.problem import VehicleTracking

MAX_CLOCK_OFFSET_S = 2.0  # the two robots' clock offsets searched
MAX_RIGID_CHI2 = 9.0  # a rigid-stack fit worse than this (reduced chi-square): no clock offset from it


def planar(track: PoseTrack, spec: VehicleTracking, basis: np.ndarray) -> np.ndarray:
    """A body's planar CoM and heading (unwrapped) on its own valid samples: rows t, x, y, theta."""
    ok = track.valid
    rot = Rotation.from_quat(track.quat[ok])
    com, xaxis, _ = body_axes(rot, track.position[ok], spec)
    return np.vstack([track.t[ok], com @ basis[0], com @ basis[1],
                      np.unwrap(np.arctan2(xaxis @ basis[1], xaxis @ basis[0]))])


@dataclass(frozen=True)
class ClockOffset:
    """AB2's clock minus AB1's [s], its standard error [s] and the rigid-stack fit's reduced chi-square."""

    offset_s: float
    se_s: float
    chi2: float


def clock_offset(p1: np.ndarray, p2: np.ndarray, tq: np.ndarray, q4: np.ndarray, t_end: float) -> ClockOffset | None:
    """AB2's clock offset from the rigid stack: while both grip the handrail, L2, L3 and L4 turn
    together about the joint by q4, so in AB1's body frame AB2's CoM is J + R(q4) v and its heading
    AB1's + q4 + c, for constants J, v, c. AB2's stamps (`p2`, rows t x y theta as `_planar`) are
    shifted until they fit that best; AB1's (`p1`) and q4 share one clock.

    Uses the samples from up to 2 s before the joint first moves to `t_end` (the release): the rest
    pins the constants, the toss the shift. None where the joint does not move there."""
    moved = np.flatnonzero(np.abs(q4 - q4[0]) > max(5.0 * diff_noise(q4), math.radians(0.5)))
    if moved.size == 0 or tq[moved[0]] >= t_end:
        return None
    t1 = p1[0]
    w = (t1 >= tq[moved[0]] - 2.0) & (t1 <= t_end)
    if np.count_nonzero(w) < 10:
        return None
    tw, x1, y1, th1 = p1[:, w]
    q = np.interp(tw, tq, q4)
    c, s = np.cos(q), np.sin(q)
    one, zero = np.ones_like(q), np.zeros_like(q)
    c1, s1 = np.cos(th1), np.sin(th1)

    # AB2 smoothed before it is shifted: interpolating raw samples halves their noise's variance midway
    # between two, which would draw the offset to half a sample.
    from scipy.interpolate import make_smoothing_spline

    smooth = [make_smoothing_spline(p2[0], p2[k]) for k in (1, 2, 3)]

    def residuals(d: float, m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """The fit's residuals (positions in AB1's frame, then the turn) on the samples `m` (default:
        those AB2 covers at this shift), and `m`."""
        at = tw + d
        if m is None:
            m = (at >= p2[0, 0]) & (at <= p2[0, -1])
            if m.sum() < 0.8 * m.size:
                return None
        x2, y2, th2 = (sp(at[m]) for sp in smooth)
        dx, dy = x2 - x1[m], y2 - y1[m]
        rel = np.concatenate([c1[m] * dx + s1[m] * dy, -s1[m] * dx + c1[m] * dy])  # AB2's CoM in AB1's frame
        design = np.vstack([np.column_stack([one[m], zero[m], c[m], -s[m]]),
                            np.column_stack([zero[m], one[m], s[m], c[m]])])
        coef, *_ = np.linalg.lstsq(design, rel, rcond=None)
        turn = th2 - th1[m] - q[m]
        return np.concatenate([rel - design @ coef, turn - turn.mean()]), m

    scale = np.ones(3)  # each channel's noise, from the residuals at the best coarse offset

    def cost(d: float, m: np.ndarray | None = None) -> float:
        """The noise-weighted sum of squares per sample used, times all samples (comparable across d)."""
        got = residuals(d, m)
        if got is None:
            return math.inf
        r, m = got
        k = int(m.sum())
        return float(sum(np.sum((r[j * k:(j + 1) * k] / scale[j]) ** 2) for j in range(3)) / k * m.size)

    coarse = np.arange(-MAX_CLOCK_OFFSET_S, MAX_CLOCK_OFFSET_S + 1e-9, 0.005)
    for _ in range(2):  # weights from the best coarse offset's residuals, then the search again
        costs = np.array([cost(d) for d in coarse])
        if not np.isfinite(costs).any():
            return None
        r, m = residuals(float(coarse[int(np.argmin(costs))]))
        k = int(m.sum())
        scale = np.array([max(diff_noise(r[j * k:(j + 1) * k]), 1e-12) for j in range(3)])
    # Near it, on the samples AB2 covers at every shift tried (so the cost is smooth in d): a parabola.
    centre = float(coarse[int(np.argmin(costs))])
    fine = centre + np.arange(-0.02, 0.02 + 1e-9, 0.0005)
    fixed = (tw + fine[0] >= p2[0, 0]) & (tw + fine[-1] <= p2[0, -1])
    if fixed.sum() < 10:
        return None
    f = np.array([cost(d, fixed) for d in fine])
    near = np.abs(fine - fine[int(np.argmin(f))]) <= 0.006
    a2, a1, _ = np.polyfit(fine[near] - centre, f[near], 2)
    if a2 <= 0:
        return None
    best = centre - a1 / (2.0 * a2)
    chi2 = cost(best, fixed) / (3 * tw.size - 5)
    # cost(d) ~ cost(best) + a2 (d - best)^2: one standard error where it has risen by one, widened
    # by the fit's reduced chi-square where that is above one.
    se = math.sqrt(max(chi2, 1.0) / a2)
    return ClockOffset(float(best), se, chi2)


def align(ab1: PoseTrack, ab2: PoseTrack, spec1: VehicleTracking, spec2: VehicleTracking, basis: np.ndarray,
          q4: Series | None, release_s: float | None) -> tuple[PoseTrack, str, str]:
    """AB2's track with its clock offset taken out where the rigid stack tells it (`clock_offset`),
    the header's `clock_offset_ab2_s` and a line for the summary."""
    found = None
    if q4 is not None and ab2.valid.sum() > 2 and release_s is not None:
        ok = np.isfinite(q4.value)
        found = clock_offset(planar(ab1, spec1, basis), planar(ab2, spec2, basis), q4.t[ok], q4.value[ok],
                             release_s)
    if found is None:
        return (ab2, "not estimated (needs AB1's joint telemetry moving before a known release)",
                "AB2's clock offset: not estimated (needs q4 telemetry and a release); clocks taken as they are")
    if found.chi2 > MAX_RIGID_CHI2:
        return (ab2, f"not applied: the stack does not turn rigidly about the joint before the release at any "
                     f"offset (reduced chi-square {found.chi2:.3g})",
                f"AB2's clock offset: not applied (the stack is not rigid before the release: reduced chi-square "
                f"{found.chi2:.3g} at the best offset {found.offset_s * 1e3:+.1f} ms)")
    return (ab2.shifted(-found.offset_s), f"{found.offset_s:.6f} +- {found.se_s:.6f} (taken out of AB2's stamps)",
            f"AB2's clock is {found.offset_s * 1e3:+.1f} +- {found.se_s * 1e3:.1f} ms off AB1's (from the rigid "
            "stack before the release): taken out")
