"""Fit the problem's servo model to a recording's joint: q4 against its command q4_cmd.

The diagnosis replays the measured q4, so the vehicles never show how the servo follows its
command; q4 and q4_cmd do. The command is remade with Ruckig (`prepare.remade_command`), flown
through the reference simulator on the given model (the calibrated masses and gripper latency:
the load the servo drives), and the servo model's two main parameters (`FITTED`) are fitted by
least squares, on a log scale, to the measured q4 from the toss start until SETTLE_S after the
command has ended, weighted by the joint's noise. The 95 % intervals come from the Jacobian,
widened by the fit's reduced chi-square where it is above 1, combined with MODEL_REL_ERROR. A
servo slowdown of the diagnosis is this fit's job too: a slow joint is a servo with other
parameters.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from hopplan.diagnose import simulators
from hopplan.diagnose.prepare import JOINT, Prepared, remade_command
from hopplan.errors import HopplanError
from hopplan.model import HopModel
from hopplan.problem import MAX_GAIN_N_M_S_RAD, MAX_SPEED_RAD_S, Problem
from hopplan.servo import SERVOS

# The parameters fitted per servo model ([servo.<model>] keys), each positive; the others are kept.
FITTED = {"position_loop": ("kp_n_m_rad", "kd_n_m_s_rad"), "rate_loop": ("gain_n_m_s_rad", "max_rate_rad_s")}
SETTLE_S = 1.0  # the fit reads the joint this long past the command's end (the brake's settling)
SMALLEST = 1e-3  # a fitted parameter's lower bound (log scale: positive)
# Error the fit itself adds, relative to each value, combined with the statistical interval: a
# quantised encoder at 100 Hz biases a two-parameter fit by a few 1e-4 (a rate loop's w_max came
# out 0.6003 [0.6001, 0.6005] rad/s for 0.6 without it), more on the position loop (kp 397 for 400).
MODEL_REL_ERROR = 0.01


@dataclass(frozen=True)
class ServoFit:
    """The servo model's fitted parameters ([servo.<model>] key -> value, 95 % interval)."""

    model: str
    values: dict[str, float]
    ci95: dict[str, tuple[float, float]]
    rms_before_rad: float  # q4 against the problem's servo
    rms_after_rad: float  # q4 against the fitted one
    samples: int


def fit_servo(prep: Prepared, model: HopModel) -> ServoFit | str:
    """The problem's servo model fitted to the recording's q4 and q4_cmd, flown on `model` (the
    calibrated set-up); or why it cannot be fitted."""
    problem = model.problem
    name = problem.servo.model
    rec = prep.recording
    if not (rec.has("q4") and rec.has("q4_cmd")):
        return "the servo is fitted from q4 against q4_cmd: the recording lacks " + \
            " and ".join(c for c in ("q4", "q4_cmd") if not rec.has(c))
    if name not in FITTED:
        return f"the {name} servo model has no parameters to fit"
    t0 = prep.toss_start_s
    command = remade_command(model, rec, prep.command, t0, prep.release_time_s)
    if isinstance(command, str):
        return f"the recorded command cannot be flown: {command}"
    keys = FITTED[name]
    spec = getattr(problem.servo, name)
    x0 = np.array([getattr(spec, k) for k in keys], dtype=float)
    upper = np.array([_upper(problem, k) for k in keys])
    t = prep.t
    q4 = prep.observed[JOINT]
    use = (t >= t0) & (t <= t0 + command.end_time_s + SETTLE_S) & np.isfinite(q4)
    times = np.concatenate([[0.0], t[use] - t0])
    sigma = prep.sigma[JOINT]

    def residuals(z: np.ndarray) -> np.ndarray:
        servo = SERVOS[name].from_spec(problem.servo.model_copy(
            update={name: spec.model_copy(update=dict(zip(keys, np.exp(z).tolist(), strict=True)))}))
        try:
            hop = simulators.fly(model, command, servo=servo, stack=prep.stack,
                                 release_time_s=prep.release_time_s - t0, times=times)
        except HopplanError:  # the joint never reaches its release: as far off as the command's whole stroke
            return np.full(int(use.sum()), abs(command.release_rad - command.start_rad) / sigma)
        return (hop.columns["q4"][1:] - q4[use]) / sigma

    z0 = np.log(np.clip(x0, SMALLEST * 2, upper / 2))
    r0 = residuals(z0)
    sol = least_squares(residuals, z0, bounds=(np.log(SMALLEST), np.log(upper)), diff_step=1e-3, x_scale=1.0)
    chi2, n = float(np.sum(sol.fun**2)), sol.fun.size
    half = np.hypot(_half_widths(sol.jac, chi2 / max(n - len(keys), 1)), MODEL_REL_ERROR)  # log scale: relative
    values = {k: float(math.exp(z)) for k, z in zip(keys, sol.x, strict=True)}
    ci = {k: (float(math.exp(z - h)), float(math.exp(z + h))) for k, z, h in zip(keys, sol.x, half, strict=True)}
    return ServoFit(name, values, ci, float(np.sqrt(np.mean(r0**2))) * sigma,
                    float(np.sqrt(np.mean(sol.fun**2))) * sigma, n)


def _upper(problem: Problem, key: str) -> float:
    """The problem schema's upper bound of a fitted parameter (position_loop kp: one encoder
    count of error asks for the stall torque)."""
    s = problem.servo
    if key == "kp_n_m_rad":
        return s.stall_torque_n_m / math.radians(s.encoder_resolution_deg)
    return MAX_SPEED_RAD_S if key == "max_rate_rad_s" else MAX_GAIN_N_M_S_RAD


def _half_widths(jac: np.ndarray, reduced_chi2: float) -> np.ndarray:
    """1.96 standard deviations of each (log) variable from the Jacobian; inf where undetermined."""
    try:
        cov = np.linalg.inv(jac.T @ jac) * max(reduced_chi2, 1.0)
    except np.linalg.LinAlgError:
        return np.full(jac.shape[1], math.inf)
    return 1.96 * np.sqrt(np.clip(np.diag(cov), 0.0, None))
