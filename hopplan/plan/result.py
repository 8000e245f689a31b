"""A verified plan: the accepted toss, its command, the simulated release, and its plan.json."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hopplan.commands import JointCommand
from hopplan.model import HopModel
from hopplan.plan.collocation import Solution
from hopplan.plan.robust import Robustness
from hopplan.plan.target import Target, direction_deg, misses
from hopplan.problem import Problem
from hopplan.results import Launch, Release
from hopplan.servo import ServoModel


@dataclass(frozen=True, eq=False)
class Plan:
    """A verified plan: the collocation solution, its command and the simulated release."""

    model: HopModel
    target: Target
    start_chosen: bool  # True: the planner chose the start angle
    solution: Solution  # the accepted toss, solved for `aim`
    command: JointCommand
    release: Release  # the verification: the command flown through the servo model
    aim: np.ndarray  # the AB1 launch velocity the accepted toss was solved for [m/s]
    servo: ServoModel
    verifications: int
    iterations: int  # IPOPT iterations over all solves of this plan
    timings_s: dict = field(default_factory=dict)  # solve, command, verify, family, total
    robustness: Robustness | None = None  # the command flown by the servo family

    @property
    def problem(self) -> Problem:
        """The problem the plan was made for (its model's)."""
        return self.model.problem

    @property
    def errors(self) -> tuple[float, float]:
        """(speed error fraction, direction error [deg]) of the verified launch."""
        return misses(self.target, np.array(self.release.ab1.velocity_m_s))

    @property
    def correction(self) -> np.ndarray:
        """How far the aim had to move from the target for the servo to hit it [m/s]."""
        return self.aim - self.target.velocity

    def planned(self) -> dict[str, np.ndarray]:
        """The planned toss, which is the command: (t, q4, q4dot, q4ddot) at the [command] rate from
        rest to the release, and the torque tau4 the zero-momentum stack needs to follow it [N m]."""
        rate = self.problem.command.rate_hz
        t = np.append(np.arange(int(self.command.release_time_s * rate) + 1) / rate, self.command.release_time_s)
        q, qd, qdd = np.array([self.command.at(ti) for ti in t]).T
        tau = np.asarray(self.model.toss_maps.inverse.map(len(t))(q, qd, qdd)).ravel()
        return {"t": t, "q4": q, "q4dot": qd, "q4ddot": qdd, "tau4": tau}

    def to_json(self) -> dict:
        """plan.json: the fixed keys other tools read, then the details."""
        sol, rel, d = self.solution, self.release, self.problem.defaults.plan
        pose = self.problem.initial_pose
        speed_err, dir_err = self.errors
        planned_ab1 = Launch(tuple(sol.v_ab1), sol.spin_ab1_rad_s)
        planned_ab2 = Launch(tuple(sol.v_ab2), sol.spin_ab2_rad_s)
        return {
            "status": "ok",
            "problem": self.problem.name,
            "target": self.target.to_json(),
            "start_angle_deg": math.degrees(self.command.start_rad),
            "start_angle_chosen": self.start_chosen,
            "release_angle_deg": math.degrees(self.command.release_rad),
            "release_rate_deg_s": math.degrees(self.command.release_rate_rad_s),
            "release_time_s": self.command.release_time_s,
            "initial_pose": {"x": pose.x_m, "y": pose.y_m, "theta_deg": pose.theta_deg},
            "planned": _vehicles(planned_ab1, planned_ab2),
            "verified": _vehicles(rel.ab1, rel.ab2),
            "errors": {
                "speed_frac": speed_err,
                "direction_deg": dir_err,
                "speed_tolerance_frac": d.speed_tolerance_frac,
                "direction_tolerance_deg": d.direction_tolerance_deg,
            },
            "aim": {"direction_deg": direction_deg(self.aim), "speed": float(np.hypot(*self.aim))},
            "gripper": {"open_time_s": self.command.gripper_open_s, "latency_s": self.command.latency_s},
            "servo": self.servo.name,
            "robustness": None if self.robustness is None else self.robustness.to_json(
                d.family_speed_tolerance_frac, d.family_direction_tolerance_deg),
            "simulated_release": {"time_s": rel.time_s, "angle_deg": math.degrees(rel.angle_rad),
                                  "rate_deg_s": math.degrees(rel.rate_rad_s)},
            "planned_toss": {
                "toss_time_s": sol.toss_time_s,
                "release_angle_deg": math.degrees(sol.release_rad),
                "release_rate_deg_s": math.degrees(sol.release_rate_rad_s),
                "spin_cost": sol.spin_cost,
                "effort_cost": sol.effort_cost,
                "time_cost": sol.time_cost,
            },
            "solver": {
                "method": "direct collocation (trapezoidal), CasADi Opti + IPOPT",
                "mesh_intervals": len(sol.t) - 1,
                "iterations": self.iterations,
                "last_return_status": sol.return_status,
                "verifications": self.verifications,
                "timings_s": self.timings_s,
            },
        }


def _vehicles(ab1: Launch, ab2: Launch) -> dict:
    return {
        "ab1_direction_deg": math.degrees(ab1.direction_rad),
        "ab1_speed": ab1.speed_m_s,
        "ab1_spin_deg_s": math.degrees(ab1.spin_rad_s),
        "ab1_vx": ab1.velocity_m_s[0],
        "ab1_vy": ab1.velocity_m_s[1],
        "ab2_direction_deg": math.degrees(ab2.direction_rad),
        "ab2_speed": ab2.speed_m_s,
        "ab2_spin_deg_s": math.degrees(ab2.spin_rad_s),
    }
