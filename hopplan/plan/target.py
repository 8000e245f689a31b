"""The launch a plan aims at: AB1's velocity right after release, and how far a launch misses it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.errors import InputError


@dataclass(frozen=True)
class Target:
    """AB1's launch velocity wanted right after release: direction (CCW from table x) and speed."""

    direction_rad: float
    speed_m_s: float

    @classmethod
    def from_degrees(cls, direction_deg: float, speed_m_s: float) -> Target:
        """The target from the CLI's units (degrees, m/s); bad values are an InputError."""
        if not math.isfinite(speed_m_s) or speed_m_s <= 0:
            raise InputError(f"--speed {speed_m_s:g} m/s: the launch speed must be above 0")
        if not math.isfinite(direction_deg):
            raise InputError(f"--direction {direction_deg}: not a number of degrees")
        return cls(math.radians(direction_deg), speed_m_s)

    @property
    def velocity(self) -> np.ndarray:
        """AB1's launch velocity wanted (vx, vy) [m/s], table frame."""
        return self.speed_m_s * np.array([math.cos(self.direction_rad), math.sin(self.direction_rad)])

    def to_json(self) -> dict:
        """plan.json's `target`: direction [deg] and speed [m/s]."""
        return {"direction_deg": math.degrees(self.direction_rad), "speed": self.speed_m_s}


def direction_deg(v: np.ndarray) -> float:
    """Direction [deg, CCW from table x] of a planar vector."""
    return math.degrees(math.atan2(v[1], v[0]))


def misses(target: Target, velocity: np.ndarray) -> tuple[float, float]:
    """(speed error as a fraction of the target speed, direction error [deg]) of a launch velocity."""
    speed = float(np.hypot(*velocity))
    turn = math.remainder(math.atan2(velocity[1], velocity[0]) - target.direction_rad, math.tau)
    return (speed - target.speed_m_s) / target.speed_m_s, math.degrees(turn)
