"""Servo models of the proximal joint q4: named, parameterised, swappable.

- `ideal`: the joint follows the setpoint exactly (its torque is what that takes).
- `rate_loop`: the paper's toss model, Eq. 16-18: f4 = K4 (w_max - q4dot) toward
  the release angle, minus static (Coulomb) friction and viscous damping; after
  release it drives the rate to zero.
- `position_loop`: a PD loop on the setpoint, saturated by the MX-106's linear
  torque-speed curve (the hardware's own behaviour).

Every model's parameters and limits come from the problem file's [servo] table.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from hopplan.commands import JointCommand
from hopplan.errors import InputError
from hopplan.limits import torque_limits
from hopplan.problem import SERVO_MODELS, Problem
from hopplan.problem import Servo as ServoSpec

SETTLED_RAD_S = 1e-7  # a position loop this slow after its command ended is at rest for good


class ServoModel(Protocol):
    name: str
    prescribes: bool  # True: the joint follows the setpoint; torque() is not used

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        """Joint torque [N m] at time t [s] for joint angle q [rad] and rate qd [rad/s]."""
        ...

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        """After release: positive while the joint moves, crossing zero when it is at rest for good."""
        ...


@dataclass(frozen=True)
class IdealServo:
    name: str = "ideal"
    prescribes: bool = True

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        raise TypeError("the ideal servo prescribes the joint motion; it has no torque law")

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        return command.end_time_s - t


@dataclass(frozen=True)
class RateLoopServo:
    gain: float
    max_rate: float
    static_friction: float
    viscous_damping: float
    name: str = "rate_loop"
    prescribes: bool = False

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        target = 0.0 if released else command.direction * self.max_rate
        drive = self.gain * (target - qd) - self.viscous_damping * qd
        if released or qd * command.direction > 0:
            # Moving toward the release angle, friction opposes it; after release this law
            # holds until the joint stops (settle), so it stays smooth for the integrator.
            return drive - command.direction * self.static_friction
        # At rest: static friction holds the joint until the drive overcomes it.
        return drive - min(max(drive, -self.static_friction), self.static_friction)

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        # Braking with Coulomb friction stops in finite time; once stopped, friction holds it.
        return command.direction * qd


@dataclass(frozen=True)
class PositionLoopServo:
    kp: float
    kd: float
    spec: ServoSpec
    name: str = "position_loop"
    prescribes: bool = False

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        q_cmd, qd_cmd, _ = command.at(t)
        lo, hi = torque_limits(self.spec, qd)
        return min(max(self.kp * (q_cmd - q) + self.kd * (qd_cmd - qd), lo), hi)

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        # At rest relative to the body (it may hold a small offset against the spin's
        # centrifugal torque, so the angle is not asked to equal the setpoint).
        if t < command.end_time_s:
            return 1.0
        return abs(qd) / SETTLED_RAD_S - 1.0


def make_servo(problem: Problem, name: str | None = None) -> ServoModel:
    """The servo model `name` (default: the problem file's [servo] model) with its parameters."""
    spec = problem.servo
    name = name or spec.model
    if name == "ideal":
        return IdealServo()
    if name == "rate_loop":
        r = spec.rate_loop
        return RateLoopServo(r.gain_n_m_s_rad, r.max_rate_rad_s, r.static_friction_n_m,
                             r.viscous_damping_n_m_s_rad)
    if name == "position_loop":
        p = spec.position_loop
        return PositionLoopServo(p.kp_n_m_rad, p.kd_n_m_s_rad, spec)
    raise InputError(f"--servo: unknown servo model {name!r}; choose one of {', '.join(SERVO_MODELS)}")
