"""The limits a toss runs into, each written once, and the names reports give them.

- the servo's torque-speed line (`torque_line`, `torque_limits`, `torque_use`),
- the rate cap: the command's velocity limit or the servo's no-load speed (`rate_cap`),
- the jerk-limited run-up from rest to a rate (`distance_to_reach`, `rate_within`),
- the braking room from the release angle to the joint limit ahead (`braking_room`),

and from them the fastest release rate a toss between two angles may have before its
torque is checked (`fastest_rate`). The planner, its release map, the collocation, the
sweeps and the servo models all call these. The values themselves live in the problem
file ([servo], [command], [joints.q4]). The line, the run-up and the room take numbers
or CasADi symbols (the run-up with `ops=casadi`), so the collocation states the same
limits as the numeric code.

numpy is imported where used: the servo registry imports this module, and the problem
schema and the CLI's help texts import the registry.
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from hopplan.problem import Problem
    from hopplan.problem import Servo as ServoSpec

COMMAND_VELOCITY = "command max_velocity_rad_s"
NO_LOAD_SPEED = "servo no_load_speed_rad_s"
RUN_UP = ("run-up distance |release - start| under command max_acceleration_rad_s2 / max_jerk_rad_s3"
          " and the servo's settle cruise")
BRAKE = "braking distance from the release angle to the q4 joint limit"
TORQUE_SPEED = "servo torque-speed curve (stall_torque_n_m, no_load_speed_rad_s)"
DIRECTION = "q4 joint limits (the launch directions the release angles reach)"

RATE_BISECTIONS = 40  # halvings of the rate interval when inverting the run-up with a cruise
SQRT_FLOOR = 1e-12  # the run-up's sqrt is taken of at least this rate [rad/s]: finite derivatives at rest


class _Floats:
    """The operations `distance_to_reach` needs, on Python floats (CasADi has the same names)."""

    sqrt = staticmethod(math.sqrt)
    fmax = staticmethod(max)

    @staticmethod
    def if_else(condition: bool, if_true: float, if_false: float) -> float:
        """`if_true` where `condition` holds, else `if_false` (CasADi's `if_else` on floats)."""
        return if_true if condition else if_false


FLOATS = _Floats()


def torque_line(spec: ServoSpec, rate_rad_s: Any) -> tuple[Any, Any]:
    """The motor's linear torque-speed lines at this joint rate, uncapped: (lowest, highest) [N m].

    Driving along the motion the torque falls from stall at rest to zero at the no-load speed:
    highest = stall (1 - w), lowest = -stall (1 + w), w = rate / no-load speed. Works on floats,
    arrays and CasADi symbols; `torque_limits` adds the caps.
    """
    stall, w0 = spec.stall_torque_n_m, spec.no_load_speed_rad_s
    return -stall * (1 + rate_rad_s / w0), stall * (1 - rate_rad_s / w0)


def torque_limits(spec: ServoSpec, rate_rad_s: float) -> tuple[float, float]:
    """(lowest, highest) joint torque [N m] the motor gives at this joint rate [rad/s].

    The torque-speed line (`torque_line`), never beyond stall and never reversed: braking
    against the motion it is capped at stall, and past the no-load speed it gives no drive.
    """
    lo, hi = torque_line(spec, rate_rad_s)
    stall = spec.stall_torque_n_m
    return max(min(lo, 0.0), -stall), min(max(hi, 0.0), stall)


def torque_use(spec: ServoSpec, rates_rad_s: Any, torques_n_m: Any) -> float:
    """Largest |torque| as a fraction of the torque-speed curve at its rate (1 = on the curve)."""
    import numpy as np

    worst = 0.0
    for rate, tau in zip(np.ravel(rates_rad_s), np.ravel(torques_n_m), strict=True):
        lo, hi = torque_limits(spec, float(rate))
        bound = hi if tau >= 0 else -lo
        worst = max(worst, abs(tau) / bound if bound > 0 else (0.0 if tau == 0 else math.inf))
    return worst


def rate_cap(problem: Problem) -> tuple[float, str]:
    """The fastest the joint may move [rad/s], the command's velocity limit or the servo's
    no-load speed, whichever is lower, and the name of the one that binds (the command's on a tie)."""
    command, no_load = problem.command.max_velocity_rad_s, problem.servo.no_load_speed_rad_s
    return (command, COMMAND_VELOCITY) if command <= no_load else (no_load, NO_LOAD_SPEED)


def distance_to_reach(rate_rad_s: Any, accel_rad_s2: float, jerk_rad_s3: float, ops: Any = FLOATS) -> Any:
    """Shortest distance [rad] to go from rest to `rate` [rad/s], zero acceleration at both ends.

    The same distance brakes from `rate` to rest; Ruckig's time-optimal profile does both.
    `ops` gives sqrt, fmax and if_else: floats by default, or the `casadi` module for symbols.
    """
    corner = accel_rad_s2**2 / jerk_rad_s3  # rate at which the acceleration first saturates
    jerk_only = rate_rad_s * ops.sqrt(ops.fmax(rate_rad_s, SQRT_FLOOR) / jerk_rad_s3)
    saturated = 0.5 * rate_rad_s * (rate_rad_s / accel_rad_s2 + accel_rad_s2 / jerk_rad_s3)
    return ops.if_else(rate_rad_s <= corner, jerk_only, saturated)


def rate_within(distance_rad: Any, accel_rad_s2: float, jerk_rad_s3: float, settle_s: float = 0.0) -> Any:
    """Highest rate [rad/s] reachable from rest (or brakeable to rest) within `distance` [rad],
    the inverse of `distance_to_reach`; with `settle_s`, the distance must also hold a cruise at
    that rate for `settle_s` seconds (the inverse of `run_up`). Takes a float (gives a float)
    or an array (gives an array)."""
    import numpy as np

    d = np.maximum(np.asarray(distance_rad, dtype=float), 0.0)
    corner = accel_rad_s2**2 / jerk_rad_s3
    jerk_only = (d * math.sqrt(jerk_rad_s3)) ** (2.0 / 3.0)
    saturated = 0.5 * (-corner + np.sqrt(corner**2 + 8.0 * accel_rad_s2 * d))
    rate = np.where(d <= distance_to_reach(corner, accel_rad_s2, jerk_rad_s3), jerk_only, saturated)
    if settle_s > 0:  # run_up rises with the rate: bisect between 0 and the rate without a cruise
        ops = SimpleNamespace(sqrt=np.sqrt, fmax=np.fmax, if_else=np.where)
        lo, hi = np.zeros_like(rate), rate
        for _ in range(RATE_BISECTIONS):
            mid = 0.5 * (lo + hi)
            fits = run_up(mid, accel_rad_s2, jerk_rad_s3, settle_s, ops) <= d
            lo, hi = np.where(fits, mid, lo), np.where(fits, hi, mid)
        rate = lo
    return float(rate) if rate.ndim == 0 else rate


def run_up(rate_rad_s: Any, accel_rad_s2: float, jerk_rad_s3: float, settle_s: float, ops: Any = FLOATS) -> Any:
    """Distance [rad] a toss needs from rest to its release at `rate`: the jerk-limited ramp
    (`distance_to_reach`) and then a cruise at that rate for `settle_s` seconds, long enough
    for the servo to settle onto the command before the release (`plan.robust.settle_time_s`)."""
    return distance_to_reach(rate_rad_s, accel_rad_s2, jerk_rad_s3, ops) + rate_rad_s * settle_s


def braking_room(release_rad: Any, sign: Any, lower_rad: float, upper_rad: float) -> Any:
    """Distance [rad] from the release angle to the joint limit ahead of a toss of direction
    `sign` (+1: q4 rising, toward `upper_rad`; -1: toward `lower_rad`): the room the brake has.

    Written without a branch, so that `sign` may be a float, an array or a CasADi symbol.
    """
    return 0.5 * (1 + sign) * (upper_rad - release_rad) + 0.5 * (1 - sign) * (release_rad - lower_rad)


def fastest_rate(problem: Problem, start_rad: Any, release_rad: Any, settle_s: float = 0.0) -> tuple[Any, Any]:
    """The fastest release rate [rad/s] (unsigned) of a toss from `start` at rest to `release`,
    before its torque is checked, and the name of the limit that sets it.

    The lowest of the rate cap, the rate the command's acceleration and jerk reach over the
    run-up |release - start| (leaving a cruise of `settle_s` seconds at that rate), and the rate
    that still brakes to rest inside the q4 joint limits
    (on a tie the first of these). Floats give (float, str); arrays give arrays.
    """
    import numpy as np

    c, q4 = problem.command, problem.joints.q4
    start, release = np.asarray(start_rad, dtype=float), np.asarray(release_rad, dtype=float)
    cap, cap_name = rate_cap(problem)
    room = braking_room(release, np.sign(release - start), q4.lower, q4.upper)
    caps = np.stack(np.broadcast_arrays(
        cap,
        rate_within(np.abs(release - start), c.max_acceleration_rad_s2, c.max_jerk_rad_s3, settle_s),
        rate_within(room, c.max_acceleration_rad_s2, c.max_jerk_rad_s3),
    ), axis=-1)
    which = np.argmin(caps, axis=-1)
    rate = np.take_along_axis(caps, which[..., None], axis=-1)[..., 0]
    names = np.array([cap_name, RUN_UP, BRAKE])[which]
    return (float(rate), str(names)) if rate.ndim == 0 else (rate, names)
