"""Locate where a prediction leaves the recording's noise band, and read the residual's shape.

Each channel's residual, in units of its noise, is averaged over BAND_WINDOW_S within each
phase (rest, toss, coast); where that mean leaves the band (BAND_Z of its standard errors for
poses, or the model's accuracy MODEL_WINDOW where that is wider; JOINT_BAND encoder steps for q4)
is the mismatch. Its shape is read off the vehicles' CoMs: a system-CoM drift (a force), a
separation gap growing linearly (a velocity step at release) or quadratically, the joint leaving
its command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.diagnose import simulators
from hopplan.diagnose.prepare import JOINT, Prepared

BAND_WINDOW_S = 0.5  # residual smoothing window of the mismatch location
BAND_Z = 6.0  # a smoothed residual beyond this many of its standard errors leaves the noise band
JOINT_BAND = 3.0  # q4 leaves its band where it departs from the tracker by 3 encoder steps
# The model's own accuracy, measured against the independent engine: on MuJoCo's nominal flights
# measured with 0.01 mm and 5e-5 rad of noise, the nominal fit's residual has an RMS of up to
# 0.04 mm and 0.0004 rad and window means of up to 0.08 mm and 0.0006 rad (the replayed joint's
# encoder steps, the engine's soft weld). A pose channel's band unit adds MODEL_RMS to its noise (in
# quadrature), and its window means leave the band only beyond MODEL_WINDOW (2.5x the largest seen):
# without them a 0.1 mm mocap called every nominal MuJoCo flight an unexplained mismatch, and a
# table tilt that the fit found to 0.1 % was not named. At 0.5 mm and 0.003 rad of noise they add
# 0.5 % and 1.4 % to the unit and leave the band as it was.
MODEL_RMS = {"position": 5e-5, "angle": 5e-4}  # [m], [rad]
MODEL_WINDOW = {"position": 2e-4, "angle": 1.5e-3}  # [m], [rad]
PHASES = ("rest", "toss", "coast")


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
        """The mismatch for the diagnosis's JSON."""
        return {"phase": self.phase, "t_start": self.t_start, "t_end": self.t_end,
                "channels": list(self.channels), "by_phase": self.by_phase, "shapes": list(self.shapes)}

    def outside(self, channel: str) -> bool:
        """The channel leaves its band in the toss or the coast."""
        return channel in self.by_phase["toss"] + self.by_phase["coast"]


def phase_of(prep: Prepared, t: np.ndarray) -> np.ndarray:
    """The phase (rest, toss, coast) at each time t [s]."""
    return np.where(t < prep.toss_start_s, "rest", np.where(t <= prep.release_time_s, "toss", "coast"))


def accuracy(c: str, of: dict[str, float]) -> float:
    """A pose channel's entry of MODEL_RMS or MODEL_WINDOW."""
    return of["angle" if c.endswith("theta") else "position"]


def band_sigma(prep: Prepared, c: str) -> float:
    """The noise band's unit: the channel's noise with the model's accuracy (MODEL_RMS); for q4 at
    least one encoder step (a real servo tracks its command well but not perfectly, within about a
    step of the fitted tracker)."""
    if c != JOINT:
        return math.hypot(prep.sigma[c], accuracy(c, MODEL_RMS))
    return max(prep.sigma[c], math.radians(prep.problem.servo.encoder_resolution_deg))


def band(prep: Prepared, pred: dict[str, np.ndarray],
         channels: tuple[str, ...] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per channel (of `channels`, default all): the residual in units of its band sigma
    (`band_sigma`), its BAND_WINDOW_S mean within each phase (no window straddles two), and the
    level that mean leaves the band at."""
    t = prep.t
    w = max(3, round(BAND_WINDOW_S / np.median(np.diff(t))))
    phases = phase_of(prep, t)
    out = {}
    for c in prep.channels if channels is None else channels:
        z = (prep.observed[c] - pred[c]) / band_sigma(prep, c)
        z0 = np.where(np.isfinite(z), z, 0.0)
        mean = np.zeros_like(z0)
        for ph in PHASES:
            m = phases == ph
            if np.any(m):
                k = min(w, int(m.sum()))
                mean[m] = np.convolve(z0[m], np.ones(k) / k, mode="same")
        # q4 is smooth by nature: it leaves its band 3 encoder steps off the tracker; a pose channel
        # where its window mean is BAND_Z of that mean's standard errors off, or the model's MODEL_WINDOW.
        out[c] = (z, mean, JOINT_BAND if c == JOINT else
                  max(BAND_Z / math.sqrt(w), accuracy(c, MODEL_WINDOW) / band_sigma(prep, c)))
    return out


def locate(prep: Prepared, pred: dict[str, np.ndarray], channels: tuple[str, ...] | None = None) -> Mismatch:
    """Per channel (of `channels`, default all) and phase, where the residual's window mean leaves
    the noise band; its shape."""
    t = prep.t
    phases = phase_of(prep, t)
    first: dict[str, float] = {}
    last: dict[str, float] = {}
    by_phase: dict[str, list[str]] = {ph: [] for ph in PHASES}
    for c, (_, mean, level) in band(prep, pred, channels).items():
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
    q4 = prep.joint.values(prep.t)[0]
    lever1, lever4 = simulators.body_levers(prep.model, poses["ab1_theta"], poses["ab2_theta"], q4, prep.stack.q6_rad)
    p1 = np.column_stack([poses["ab1_x"], poses["ab1_y"]])
    p4 = np.column_stack([poses["ab2_x"], poses["ab2_y"]])
    return p1 - lever1, p4 - lever4


def _shapes(prep: Prepared, pred: dict[str, np.ndarray]) -> tuple[str, ...]:
    """What the residual's form says (system CoM drift, velocity step, joint lag)."""
    t, out = prep.t, []
    m1, m2 = prep.model.vehicle_mass("AB1"), prep.model.vehicle_mass("AB2")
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
        if r.size and np.max(np.abs(r)) > 5 * band_sigma(prep, JOINT):
            out.append(f"q4 departs from its command before release by up to "
                       f"{math.degrees(np.max(np.abs(r))):.2f} deg (the joint lags or slows)")
    return tuple(out)


def rms(prep: Prepared, pred: dict[str, np.ndarray]) -> dict[str, float]:
    """RMS residual per channel [m or rad]."""
    return {c: float(np.sqrt(np.nanmean((prep.observed[c] - pred[c]) ** 2))) for c in prep.channels}
