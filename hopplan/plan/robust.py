"""Robust release: the servo family every plan is flown by, and the settle time of its cruise.

A plan's command ramps to its release rate and then cruises at it (`commands.make_command`,
time-optimal with the rate as its velocity limit); the gripper opens during the cruise. Once
a servo has settled onto a constant-rate command, the joint moves at the commanded rate
whatever its gains, so the launch no longer depends on the servo's transient.

`settle_time_s` is how long that cruise must last: SETTLE_TIME_CONSTANTS time constants of
the slowest member of the family. A position loop (PD, kp and kd) on the joint's effective
inertia I(q4) has error dynamics I e'' + kd e' + kp e = 0; its slowest decay rate is
kd / (2 I) when underdamped, (kd - sqrt(kd^2 - 4 I kp)) / (2 I) when overdamped, lowest at
the largest I over the joint range. The ideal servo settles at once.

`FAMILY_GAINS`: the family is the ideal servo and the problem file's position loop at its
own gains and at 0.4x and 2.5x (kp and kd scaled together). The rate_loop model (Eq. 16-18)
follows no profile (it runs at its own rate to the goal angle), so it is no member: it is the
paper's model for the sweeps and the diagnosis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.commands import JointCommand
from hopplan.model import HopModel
from hopplan.plan.target import Target, misses
from hopplan.results import Release
from hopplan.servo import IdealServo, PositionLoopServo, ServoModel
from hopplan.simulate import launch

FAMILY_GAINS = (0.4, 1.0, 2.5)  # position-loop gain factors of the family (kp and kd together)
SETTLE_TIME_CONSTANTS = 3.0  # the cruise lasts this many of the slowest member's time constants
# Integrator tolerance of a plan's flights (the verification and the family): the launch to a few
# 1e-6 of itself, 1e3 times below the tolerances, in half the time of the simulator's default 1e-9.
FLIGHT_RTOL = 1e-6
INERTIA_GRID = 64  # q4 angles over the joint range the largest effective inertia is sought on


def family(model: HopModel) -> dict[str, ServoModel]:
    """The servo family, by label: ideal, and the problem's position loop at FAMILY_GAINS."""
    p = model.problem.servo
    members: dict[str, ServoModel] = {"ideal": IdealServo()}
    for g in FAMILY_GAINS:
        members[f"position_loop x{g:g}"] = PositionLoopServo(g * p.position_loop.kp_n_m_rad,
                                                             g * p.position_loop.kd_n_m_s_rad, p)
    return members


def largest_inertia(model: HopModel) -> float:
    """The zero-momentum effective inertia of q4 [kg m^2], largest over the joint range."""
    def build() -> float:
        q4 = model.problem.joints.q4
        q = np.linspace(q4.lower, q4.upper, INERTIA_GRID)
        inverse = model.toss_maps.inverse.map(INERTIA_GRID)
        zeros = np.zeros(INERTIA_GRID)
        inertia = np.asarray(inverse(q, zeros, np.ones(INERTIA_GRID))) - np.asarray(inverse(q, zeros, zeros))
        return float(np.max(inertia))
    return model.cached(("plan.largest_inertia",), build)


def decay_rate(kp: float, kd: float, inertia: float) -> float:
    """Slowest decay rate [1/s] of a PD loop (kp [N m/rad], kd [N m s/rad]) on `inertia` [kg m^2]."""
    disc = kd * kd - 4.0 * inertia * kp
    return (kd - math.sqrt(disc)) / (2.0 * inertia) if disc > 0 else kd / (2.0 * inertia)


def slowest_decay_rate(model: HopModel) -> float:
    """The slowest decay rate [1/s] of the family's position loops, at the largest inertia."""
    inertia = largest_inertia(model)
    return min(decay_rate(s.kp_n_m_rad, s.kd_n_m_s_rad, inertia)
               for s in family(model).values() if isinstance(s, PositionLoopServo))


def settle_time_s(model: HopModel) -> float:
    """How long the command cruises at the release rate before the release [s], at least:
    SETTLE_TIME_CONSTANTS over the slowest decay rate of the family's position loops (the
    verification lengthens it where the family has not settled, `verify`)."""
    return SETTLE_TIME_CONSTANTS / slowest_decay_rate(model)


@dataclass(frozen=True)
class Member:
    """One servo's flight of a command: its launch and its misses of the target."""

    release: Release
    speed_error_frac: float
    direction_error_deg: float


@dataclass(frozen=True)
class Robustness:
    """The command flown by every servo of the family, the worst misses, and the settle cruise
    the command's run-up held before the release [s]."""

    members: dict[str, Member]
    settle_s: float

    @property
    def worst_speed_frac(self) -> float:
        """Largest |speed error| over the family, as a fraction of the target speed."""
        return max(abs(m.speed_error_frac) for m in self.members.values())

    @property
    def worst_direction_deg(self) -> float:
        """Largest |direction error| over the family [deg]."""
        return max(abs(m.direction_error_deg) for m in self.members.values())

    def spread(self) -> str:
        """One line: each member's speed and direction miss."""
        return "; ".join(f"{name} {100 * m.speed_error_frac:+.2f} % {m.direction_error_deg:+.2f} deg"
                         for name, m in self.members.items())

    def score(self, speed_tolerance: float, direction_tolerance: float) -> float:
        """The worst miss as a fraction of its tolerance (at most 1: the family is on the target)."""
        return max(self.worst_speed_frac / speed_tolerance, self.worst_direction_deg / direction_tolerance)

    def to_json(self, speed_tolerance: float, direction_tolerance: float) -> dict:
        """plan.json's `robustness`: each member's launch and misses, the worst, the tolerances."""
        return {
            "members": {
                name: {"ab1_speed": m.release.ab1.speed_m_s,
                       "ab1_direction_deg": math.degrees(m.release.ab1.direction_rad),
                       "release_rate_deg_s": math.degrees(m.release.rate_rad_s),
                       "speed_error_frac": m.speed_error_frac, "direction_error_deg": m.direction_error_deg}
                for name, m in self.members.items()},
            "worst_speed_error_frac": self.worst_speed_frac,
            "worst_direction_error_deg": self.worst_direction_deg,
            "speed_tolerance_frac": speed_tolerance,
            "direction_tolerance_deg": direction_tolerance,
            "settle_time_s": self.settle_s,
        }


def fly_family(model: HopModel, command: JointCommand, target: Target, open_time_s: float, settle_s: float,
               flown: tuple[ServoModel, Release] | None = None) -> Robustness:
    """Fly `command` (its run-up holding a cruise of `settle_s`) with every member of the family,
    the gripper commanded open at `open_time_s` (the simulator parts the vehicles [gripper]
    latency_s later). `flown`, a servo and its flight of this command already made (the
    verification's), is reused for the member it equals."""
    members = {}
    for name, servo in family(model).items():
        if flown is not None and flown[0] == servo:
            rel = flown[1]
        else:
            rel = launch(model, command, servo=servo, release_time_s=open_time_s, rtol=FLIGHT_RTOL)
        members[name] = Member(rel, *misses(target, np.array(rel.ab1.velocity_m_s)))
    return Robustness(members, settle_s)
