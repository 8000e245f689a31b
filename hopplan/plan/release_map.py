"""The launch velocities a toss can give AB1, over all start and release angles.

At zero momentum with only q4 moving (docs/physics.md), AB1's launch velocity is

    v_ab1 = s * rate * R(theta1_0 + Theta(q_r) - Theta(q_s)) u(q_r),

with Theta the AB1 body's turn per radian of q4 (integrated once over the joint
range) and u(q) AB1's CoM velocity per unit q4 rate in AB1's body frame. So the
reachable set is a fan of segments: one direction per (start, release, sign),
speeds from 0 to |u| times the fastest toss there. The planner uses this map to
screen a target (is it reachable, and what is closest if not) and to pick its
initial guess; the exact problem is then solved by `hopplan.plan.collocation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hopplan.integrate import cumulative_simpson
from hopplan.limits import fastest_rate
from hopplan.model import HopModel
from hopplan.plan.robust import settle_time_s

GRID_STEP_RAD = math.radians(0.25)  # of the q4 grid the map is tabulated on
SEARCH_STEP = 4  # the free-start search uses every 4th grid angle (1 deg) for the start
PAIRS_KEPT = 32  # fixed start angles whose pairs a model keeps


@dataclass(frozen=True, eq=False)
class ReleaseMap:
    """Tabulated zero-momentum toss quantities on a q4 grid over the joint limits."""

    q: np.ndarray  # (n,) q4 grid [rad]
    turn: np.ndarray  # (n,) Theta: AB1 body turn from q[0] to q [rad]
    u: np.ndarray  # (n, 2) AB1 CoM velocity per q4 rate, AB1 body frame [m/rad]
    spin: np.ndarray  # (n,) AB1 spin per q4 rate [1]
    theta1_0: float  # AB1 body angle before the toss [rad]


def turn_table(model: HopModel, pad_rad: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """q4 grid over the joint limits (widened by `pad_rad` each side) and AB1's body turn
    Theta on it [rad]: the zero-momentum spin per q4 rate, integrated (Simpson) from the
    grid's first angle. Only differences of Theta mean anything."""
    q4 = model.problem.joints.q4
    lo, hi = q4.lower - pad_rad, q4.upper + pad_rad
    q = np.linspace(lo, hi, round((hi - lo) / GRID_STEP_RAD) + 1)
    spin = np.asarray(model.toss_maps.root_rate.map(len(q))(q, np.ones(len(q))))[2]
    return q, cumulative_simpson(spin, q)


def _build(model: HopModel) -> ReleaseMap:
    q, turn = turn_table(model)
    n = len(q)
    v_ab1, spin, _, _ = model.toss_maps.launch.map(n)(q, np.ones(n), np.zeros(n))
    theta1_0 = math.radians(model.problem.initial_pose.theta_deg)
    return ReleaseMap(q, turn, np.asarray(v_ab1).T, np.asarray(spin).ravel(), theta1_0)


def release_map(model: HopModel) -> ReleaseMap:
    """The model's release map, built once and kept on the model."""
    return model.cached(("plan.release_map",), lambda: _build(model))


@dataclass(frozen=True)
class Pairs:
    """(start, release) index pairs with the direction and fastest speed each reaches."""

    start: np.ndarray  # (m,) grid index
    release: np.ndarray  # (m,) grid index
    unit: np.ndarray  # (m, 2) launch direction (unit vector), toward the release
    max_speed: np.ndarray  # (m,) [m/s]
    max_rate: np.ndarray  # (m,) [rad/s]
    binding: np.ndarray  # (m,) name of the limit on the rate


def pairs(model: HopModel, start_rad: float | None) -> Pairs:
    """All (start, release) pairs on the release map's grid (the start fixed where given), with
    the fastest toss of each (its run-up holding the settle cruise, `robust.settle_time_s`); built
    once per start and kept on the model (the last PAIRS_KEPT)."""
    return model.cached(("plan.pairs", start_rad), lambda: _pairs(model, start_rad), size=PAIRS_KEPT)


def _pairs(model: HopModel, start_rad: float | None) -> Pairs:
    rm = release_map(model)
    n = len(rm.q)
    if start_rad is None:
        starts = np.arange(0, n, SEARCH_STEP)
        s_idx, r_idx = (a.ravel() for a in np.meshgrid(starts, np.arange(n), indexing="ij"))
        q_s = rm.q[s_idx]
        turn_s = rm.turn[s_idx]
    else:
        r_idx = np.arange(n)
        s_idx = np.full(n, -1)
        q_s = np.full(n, start_rad)
        turn_s = np.full(n, np.interp(start_rad, rm.q, rm.turn))
    q_r = rm.q[r_idx]
    keep = np.abs(q_r - q_s) > 1e-6
    s_idx, r_idx, q_s, q_r, turn_s = s_idx[keep], r_idx[keep], q_s[keep], q_r[keep], turn_s[keep]
    sign = np.sign(q_r - q_s)
    th = rm.theta1_0 + rm.turn[r_idx] - turn_s
    c, s = np.cos(th), np.sin(th)
    u = rm.u[r_idx]
    v = sign[:, None] * np.column_stack([c * u[:, 0] - s * u[:, 1], s * u[:, 0] + c * u[:, 1]])
    gain = np.hypot(v[:, 0], v[:, 1])
    rate, binding = fastest_rate(model.problem, q_s, q_r, settle_time_s(model))
    return Pairs(s_idx, r_idx, v / np.maximum(gain, 1e-300)[:, None], gain * rate, rate, binding)

