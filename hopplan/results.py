"""What a simulated hop gives: each vehicle's launch, the release, the hop's columns, the momentum check."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.model import LINKS, HopModel


@dataclass(frozen=True)
class Launch:
    """One vehicle right after release, in the table frame."""

    velocity_m_s: tuple[float, float]  # of the vehicle's CoM
    spin_rad_s: float  # angular rate of its body link

    @property
    def speed_m_s(self) -> float:
        """Speed of the vehicle's CoM [m/s]."""
        return math.hypot(*self.velocity_m_s)

    @property
    def direction_rad(self) -> float:
        """Direction of the CoM velocity in the table frame [rad]."""
        return math.atan2(self.velocity_m_s[1], self.velocity_m_s[0])

    def to_json(self) -> dict:
        """The launch as report JSON (degrees labelled)."""
        return {
            "vx": self.velocity_m_s[0],
            "vy": self.velocity_m_s[1],
            "speed": self.speed_m_s,
            "direction_deg": math.degrees(self.direction_rad),
            "spin_deg_s": math.degrees(self.spin_rad_s),
        }


@dataclass(frozen=True)
class Release:
    """The release instant: when and where q4 was, and what each vehicle leaves with."""

    time_s: float  # the release instant (the vehicles separate physics.release_delay_s later)
    angle_rad: float
    rate_rad_s: float
    ab1: Launch
    ab2: Launch
    ab1_pose: tuple[float, float, float]  # AB1 body (L1) x [m], y [m], theta [rad] at separation
    ab2_pose: tuple[float, float, float]  # AB2 body (L4)
    separation_time_s: float  # when the vehicles parted: [gripper] latency_s + release_delay_s after time_s
    ab1_com_m: tuple[float, float]  # AB1's CoM (L1 + L2) then [m]: where its coast starts

    def to_json(self) -> dict:
        """The release as report JSON (degrees labelled)."""
        return {
            "release_time_s": self.time_s,
            "release_angle_deg": math.degrees(self.angle_rad),
            "release_rate_deg_s": math.degrees(self.rate_rad_s),
            "ab1": self.ab1.to_json(),
            "ab2": self.ab2.to_json(),
            "ab1_pose": _pose_json(self.ab1_pose),
            "ab2_pose": _pose_json(self.ab2_pose),
            "relative_speed": math.dist(self.ab1.velocity_m_s, self.ab2.velocity_m_s),
        }


def _pose_json(pose: tuple[float, float, float]) -> dict:
    return {"x": pose[0], "y": pose[1], "theta_deg": math.degrees(pose[2])}


@dataclass(frozen=True, eq=False)
class Hop:
    """A simulated hop: recording-style columns, the release, and the momentum check."""

    columns: dict[str, np.ndarray]
    release: Release
    momentum_error: float  # max |h(t) - h(0)| over the peak link momentum (no external force)
    com_drift_m: float  # max distance of the system CoM from its start
    servo: str

    def summary(self) -> dict:
        """The hop's summary JSON: servo, release, momentum check."""
        return {
            "servo": self.servo,
            **self.release.to_json(),
            "momentum_check": {"relative_error": self.momentum_error, "com_drift_m": self.com_drift_m},
        }


def link_momenta(model: HopModel, cols: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    """Each link's linear momentum (x, y) [N s] and angular momentum about the table origin [N m s].

    From the columns' link CoM positions, velocities and spins; each array is (4, N) in L1..L4 order.
    """
    px, py, lz = [], [], []
    for n in LINKS:
        m, k = model.mass[n], n.lower()
        px.append(m * cols[f"{k}_vx"])
        py.append(m * cols[f"{k}_vy"])
        lz.append(m * (cols[f"{k}_x"] * cols[f"{k}_vy"] - cols[f"{k}_y"] * cols[f"{k}_vx"])
                  + model.inertia[n] * cols[f"{k}_omega"])
    return np.array(px), np.array(py), np.array(lz)


def momentum_error(model: HopModel, cols: dict[str, np.ndarray]) -> float:
    """Largest change of system momentum over the run, relative to the peak link momentum.

    Recomputed from every link's CoM velocity and spin in the columns (not from a simulator's
    state), so it checks the whole chain of toss, hand-off and coast."""
    px, py, lz = link_momenta(model, cols)
    lin = max(np.max(np.hypot(px, py)), 1e-300)
    ang = max(np.max(np.abs(lz)), 1e-300)
    dp = np.hypot(cols["px"] - cols["px"][0], cols["py"] - cols["py"][0])
    return float(max(np.max(dp) / lin, np.max(np.abs(cols["lz"] - cols["lz"][0])) / ang))
