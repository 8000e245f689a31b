"""Planning a hop: the joint motion and release that give AB1 a target launch velocity.

This module holds what the planner and its neighbours (sweep, reach) share about
the limits of a toss; the optimal-control problem lives in `hopplan.collocation`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from hopplan.commands import make_command
from hopplan.errors import InputError
from hopplan.problem import Problem
from hopplan.servo import torque_limits
from hopplan.symbolic import cached_toss_maps

# The limits a toss can run into, by the names reports use.
COMMAND_VELOCITY = "command max_velocity_rad_s"
NO_LOAD_SPEED = "servo no_load_speed_rad_s"
RUN_UP = "run-up distance |release - start| under command max_acceleration_rad_s2 / max_jerk_rad_s3"
BRAKE = "braking distance from the release angle to the q4 joint limit"
TORQUE_SPEED = "servo torque-speed curve (stall_torque_n_m, no_load_speed_rad_s)"
DIRECTION = "q4 joint limits (the launch directions the release angles reach)"

TORQUE_SAMPLES = 200  # points along a toss where the torque-speed curve is checked


def distance_to_reach(rate_rad_s: float, accel: float, jerk: float) -> float:
    """Shortest distance [rad] to go from rest to `rate` (zero acceleration at both ends)."""
    if rate_rad_s <= accel**2 / jerk:
        return rate_rad_s * math.sqrt(rate_rad_s / jerk)
    return 0.5 * rate_rad_s * (rate_rad_s / accel + accel / jerk)


def rate_within(distance_rad: float, accel: float, jerk: float) -> float:
    """Highest rate [rad/s] reachable from rest (or brakeable to rest) within `distance` [rad]."""
    corner = accel**2 / jerk  # rate at which the acceleration first saturates
    if distance_rad <= distance_to_reach(corner, accel, jerk):
        return (distance_rad * math.sqrt(jerk)) ** (2.0 / 3.0)
    return 0.5 * (-corner + math.sqrt(corner**2 + 8.0 * accel * distance_rad))


@dataclass(frozen=True)
class FastestToss:
    """The fastest toss from `start` (at rest) to `release` that the servo and command allow."""

    start_rad: float
    release_rad: float
    release_rate_rad_s: float  # signed: toward the release angle
    toss_time_s: float  # Ruckig's time-optimal toss at that rate
    binding: str  # the limit that stops a faster toss
    peak_torque_frac: float  # max over the toss of |torque| / the torque-speed limit there

    def to_json(self) -> dict:
        d = asdict(self)
        d["release_rate_deg_s"] = math.degrees(self.release_rate_rad_s)
        return d


def toss_torque_margin(problem: Problem, command_toss, direction: float) -> float:
    """Largest |torque| / torque-speed limit over a toss segment (1 = on the curve).

    The torque is what following the segment exactly takes at zero momentum
    (`TossMaps.inverse`), sampled at TORQUE_SAMPLES points.
    """
    maps = cached_toss_maps(problem)
    t = np.linspace(0.0, command_toss.duration, TORQUE_SAMPLES)
    pva = np.array([[x[0] for x in command_toss.at_time(ti)] for ti in t])
    tau = np.asarray(maps.inverse.map(len(t))(pva[:, 0], pva[:, 1], pva[:, 2])).ravel()
    worst = 0.0
    for rate, torque in zip(pva[:, 1], tau, strict=True):
        lo, hi = torque_limits(problem.servo, rate)
        bound = hi if torque >= 0 else -lo
        worst = max(worst, abs(torque) / bound if bound > 0 else math.inf)
    return worst


def fastest_toss(problem: Problem, start_rad: float, release_rad: float) -> FastestToss:
    """The fastest toss from `start` at rest to `release`, and which limit stops it.

    The rate is the smallest of: the command's velocity limit, the servo's no-load
    speed, the rate the command's acceleration and jerk limits reach over the run-up,
    and the rate that can still brake to rest inside the q4 joint limits. Where the
    torque to follow that toss leaves the torque-speed curve, the rate is lowered
    (bisection) until it fits.
    """
    problem.check_q4(start_rad, "start angle")
    problem.check_q4(release_rad, "release angle")
    if math.isclose(start_rad, release_rad, abs_tol=1e-9):
        raise InputError("start and release angle are the same: there is no toss")
    c, q4 = problem.command, problem.joints.q4
    sign = 1.0 if release_rad > start_rad else -1.0
    beyond = q4.upper - release_rad if sign > 0 else release_rad - q4.lower
    caps = {
        COMMAND_VELOCITY: c.max_velocity_rad_s,
        NO_LOAD_SPEED: problem.servo.no_load_speed_rad_s,
        RUN_UP: rate_within(abs(release_rad - start_rad), c.max_acceleration_rad_s2, c.max_jerk_rad_s3),
        BRAKE: rate_within(max(beyond, 0.0), c.max_acceleration_rad_s2, c.max_jerk_rad_s3),
    }
    binding = min(caps, key=caps.get)
    rate = caps[binding] * (1.0 - 1e-9)
    if rate <= 1e-9:
        raise InputError(
            f"release angle {math.degrees(release_rad):.4g} deg leaves no room to brake "
            f"inside the q4 joint limits"
        )

    def margin(r: float) -> tuple[float, object]:
        cmd = make_command(problem, start_rad, release_rad, sign * r)
        return toss_torque_margin(problem, cmd.toss, sign), cmd

    worst, cmd = margin(rate)
    if worst > 1.0:
        binding, lo, hi = TORQUE_SPEED, 0.0, rate
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            w, c_mid = margin(mid)
            if w <= 1.0:
                lo, worst, cmd = mid, w, c_mid
            else:
                hi = mid
            if hi - lo < 1e-6 * rate:
                break
        if lo == 0.0:
            raise InputError("no toss between these angles stays inside the servo's torque-speed curve")
        rate = lo
    return FastestToss(start_rad, release_rad, sign * rate, cmd.toss.duration, binding, worst)
