"""Servo models of the proximal joint q4: a registry of named models, one class each.

- `ideal`: the joint follows the setpoint exactly (its torque is what that takes).
- `rate_loop`: the paper's toss model, Eq. 16-18: f4 = K4 (w_max - q4dot) toward
  the release angle, minus static (Coulomb) friction and viscous damping; after
  release it drives the rate to zero. It runs to its own rate and follows no profile.
- `position_loop`: a PD loop on the setpoint, saturated by the MX-106's linear
  torque-speed curve (the hardware's own behaviour).

A model is one class with a `name`, `from_spec` (its parameters from the problem file's
[servo] table), `torque` and `settle`, added with `@register`. The problem schema
([servo] model), `make_servo` and the CLI's --servo take their names from `SERVOS`; the
simulator asks a model only for its torque and when it has settled.

This module imports nothing heavy (the problem schema and the CLI's help import it).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol, TypeVar

from hopplan.errors import InputError
from hopplan.limits import torque_limits

if TYPE_CHECKING:
    from hopplan.commands import JointCommand
    from hopplan.problem import Problem
    from hopplan.problem import Servo as ServoSpec

SETTLED_RAD_S = 1e-7  # a position loop this slow after its command ended is at rest for good


class ServoModel(Protocol):
    """What the simulator asks of a servo model of q4."""

    name: ClassVar[str]  # the name it is registered, chosen and reported by
    prescribes: ClassVar[bool]  # True: the joint follows the setpoint; torque() is not used

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        """Joint torque [N m] at time t [s] for joint angle q [rad] and rate qd [rad/s]."""
        ...

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        """After release: positive while the joint moves, crossing zero when it is at rest for good."""
        ...


S = TypeVar("S")
SERVOS: dict[str, type] = {}  # name -> servo model class (with `from_spec`), in registration order


def register(cls: type[S]) -> type[S]:
    """Add a servo model class to `SERVOS` under its `name` (a class decorator).

    The class needs the `ServoModel` members and a classmethod `from_spec(spec)` that makes
    it from the problem file's [servo] table. A name is registered once.
    """
    name = cls.name  # type: ignore[attr-defined]
    if SERVOS.get(name, cls) is not cls:
        raise ValueError(f"servo model {name!r} is registered already ({SERVOS[name].__qualname__})")
    SERVOS[name] = cls
    return cls


def servo_names() -> str:
    """The registered model names, for messages and help texts: 'ideal, rate_loop, ...'."""
    return ", ".join(SERVOS)


@register
@dataclass(frozen=True)
class IdealServo:
    """The joint follows the setpoint exactly; the simulator prescribes its motion."""

    name: ClassVar[str] = "ideal"
    prescribes: ClassVar[bool] = True

    @classmethod
    def from_spec(cls, spec: ServoSpec) -> IdealServo:
        """The ideal servo has no parameters."""
        return cls()

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        """Never asked: the ideal servo prescribes the joint motion."""
        raise TypeError("the ideal servo prescribes the joint motion; it has no torque law")

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        """At rest when the command has ended."""
        return command.end_time_s - t


@register
@dataclass(frozen=True)
class RateLoopServo:
    """The paper's toss model (Eq. 16-18): it drives toward its own maximum rate."""

    gain_n_m_s_rad: float
    max_rate_rad_s: float
    static_friction_n_m: float
    viscous_damping_n_m_s_rad: float
    name: ClassVar[str] = "rate_loop"
    prescribes: ClassVar[bool] = False

    @classmethod
    def from_spec(cls, spec: ServoSpec) -> RateLoopServo:
        """Its parameters from [servo.rate_loop]."""
        r = spec.rate_loop
        return cls(r.gain_n_m_s_rad, r.max_rate_rad_s, r.static_friction_n_m, r.viscous_damping_n_m_s_rad)

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        """K4 (w_max - q4dot) toward the release angle (to rest after release), less friction."""
        target = 0.0 if released else command.direction * self.max_rate_rad_s
        drive = self.gain_n_m_s_rad * (target - qd) - self.viscous_damping_n_m_s_rad * qd
        friction = self.static_friction_n_m
        if released or qd * command.direction > 0:
            # Moving toward the release angle, friction opposes it; after release this law
            # holds until the joint stops (settle), so it stays smooth for the integrator.
            return drive - command.direction * friction
        # At rest: static friction holds the joint until the drive overcomes it.
        return drive - min(max(drive, -friction), friction)

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        """Braking with Coulomb friction stops in finite time; once stopped, friction holds it."""
        return command.direction * qd


@register
@dataclass(frozen=True)
class PositionLoopServo:
    """A PD loop on the setpoint, saturated by the motor's torque-speed curve."""

    kp_n_m_rad: float
    kd_n_m_s_rad: float
    spec: ServoSpec  # the motor's stall torque and no-load speed
    name: ClassVar[str] = "position_loop"
    prescribes: ClassVar[bool] = False

    @classmethod
    def from_spec(cls, spec: ServoSpec) -> PositionLoopServo:
        """Its gains from [servo.position_loop], its torque-speed curve from [servo]."""
        p = spec.position_loop
        return cls(p.kp_n_m_rad, p.kd_n_m_s_rad, spec)

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        """kp (q_cmd - q) + kd (qd_cmd - qd), clipped to the torque-speed curve at qd."""
        q_cmd, qd_cmd, _ = command.at(t)
        lo, hi = torque_limits(self.spec, qd)
        return min(max(self.kp_n_m_rad * (q_cmd - q) + self.kd_n_m_s_rad * (qd_cmd - qd), lo), hi)

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        """At rest relative to the body once the command has ended (it may hold a small offset
        against the spin's centrifugal torque, so the angle is not asked to equal the setpoint)."""
        if t < command.end_time_s:
            return 1.0
        return abs(qd) / SETTLED_RAD_S - 1.0


def make_servo(problem: Problem, name: str | None = None) -> ServoModel:
    """The servo model `name` (default: the problem file's [servo] model) with its parameters."""
    spec = problem.servo
    name = name or spec.model
    if name not in SERVOS:
        raise InputError(f"--servo: unknown servo model {name!r}; choose one of {servo_names()}")
    return SERVOS[name].from_spec(spec)
