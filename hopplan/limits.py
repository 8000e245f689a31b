"""The limits a toss runs into, by the names reports use, and the jerk-limited run-up.

Shared by the planner (`hopplan.plan`), its release map and the tools that ask how
fast a toss can be (sweep, reach). The values themselves live in the problem file.
"""

from __future__ import annotations

import math

import numpy as np

from hopplan.problem import Servo
from hopplan.servo import torque_limits

COMMAND_VELOCITY = "command max_velocity_rad_s"
NO_LOAD_SPEED = "servo no_load_speed_rad_s"
RUN_UP = "run-up distance |release - start| under command max_acceleration_rad_s2 / max_jerk_rad_s3"
BRAKE = "braking distance from the release angle to the q4 joint limit"
TORQUE_SPEED = "servo torque-speed curve (stall_torque_n_m, no_load_speed_rad_s)"
DIRECTION = "q4 joint limits (the launch directions the release angles reach)"


def distance_to_reach(rate_rad_s: float, accel: float, jerk: float) -> float:
    """Shortest distance [rad] to go from rest to `rate` (zero acceleration at both ends).

    The same distance brakes from `rate` to rest; Ruckig's time-optimal profile does both.
    """
    if rate_rad_s <= accel**2 / jerk:
        return rate_rad_s * math.sqrt(rate_rad_s / jerk)
    return 0.5 * rate_rad_s * (rate_rad_s / accel + accel / jerk)


def rate_within(distance_rad, accel: float, jerk: float):
    """Highest rate [rad/s] reachable from rest (or brakeable to rest) within `distance` [rad].

    Takes a float (gives a float) or an array of distances (gives an array).
    """
    d = np.maximum(np.asarray(distance_rad, dtype=float), 0.0)
    corner = accel**2 / jerk  # rate at which the acceleration first saturates
    jerk_only = (d * math.sqrt(jerk)) ** (2.0 / 3.0)
    saturated = 0.5 * (-corner + np.sqrt(corner**2 + 8.0 * accel * d))
    rate = np.where(d <= distance_to_reach(corner, accel, jerk), jerk_only, saturated)
    return float(rate) if rate.ndim == 0 else rate


def torque_use(spec: Servo, rates_rad_s, torques_n_m) -> float:
    """Largest |torque| as a fraction of the torque-speed curve at its rate (1 = on the curve)."""
    worst = 0.0
    for rate, tau in zip(np.ravel(rates_rad_s), np.ravel(torques_n_m), strict=True):
        lo, hi = torque_limits(spec, float(rate))
        bound = hi if tau >= 0 else -lo
        worst = max(worst, abs(tau) / bound if bound > 0 else (0.0 if tau == 0 else math.inf))
    return worst
