"""Fast prediction with a compliant passive joint: q6 a torsional spring-damper (coupling_compliance).

Same model as fastsim (q4 replayed, q5 rigid, momentum from the links), but q6 moves:

- toss: zero angular momentum about the stack's CoM leaves the shape (q4, q6) with the
  reduced kinetic energy T = 1/2 qd' (K - J J' / I) qd; Lagrange's equation for q6 with
  q4 prescribed gives q6'' (tau6 = -k (q6 - q6_rest) - c q6'), and theta' = -J.qd / I.
- coast: AB1 as in fastsim. AB2 (L3 + L4) keeps its angular momentum L about its CoM; with
  m = K - J^2 / I (Routhian), m q6'' + m' q6'^2 / 2 - L^2 I' / (2 I^2) = tau6, theta' =
  (L - J q6') / I. Once the ringing has died out the rest is a rigid spin.

Both are small ODEs (solve_ivp); the inertia terms come from fastsim.Geometry (model.anchors),
their q-derivatives from central differences. The reference is simulate.simulate with
Physics(q6_spring=...); tests/test_diagnose.py compares the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from hopplan import model as M
from hopplan.fastsim import (
    POSE_COLUMNS,
    Geometry,
    Separation,
    VectorProfile,
    _cross,
    _perp,
    _rot,
    _values,
    coast_ab1,
    momenta,
    shape,
    translate,
)
from hopplan.simulate import Physics, Stack

RTOL, ATOL = 1e-7, 1e-9
JOINT_STEP_S = 0.0005  # q4, q4', q4'' are read from the profile on this grid (interpolated between)
SETTLED_RAD = 1e-7  # ringing below this (and its rate over the ringing frequency) is over
H = 1e-6  # central-difference step [rad]


def _kinematics(geom: Geometry, links: tuple[str, ...], q4: np.ndarray, q5: float, q6: np.ndarray) -> tuple:
    """Link CoMs from the subsystem CoM (N, 2) and their q4-, q6-derivatives, in the L1 frame."""
    pos, _, joints = geom.links(q4, q5, q6)
    m = {n: geom.mass[n] for n in links}
    mass = sum(m.values())
    d4 = {n: (np.zeros_like(pos[n]) if n == "L1" else _perp(pos[n] - joints["J12"])) for n in links}
    d6 = {n: (_perp(pos[n] - joints["J34"]) if n == "L4" else np.zeros_like(pos[n])) for n in links}
    com = sum(m[n] * pos[n] for n in links) / mass
    c4 = sum(m[n] * d4[n] for n in links) / mass
    c6 = sum(m[n] * d6[n] for n in links) / mass
    rel = {n: pos[n] - com for n in links}
    return rel, {n: d4[n] - c4 for n in links}, {n: d6[n] - c6 for n in links}, joints, com


def _inertia(geom: Geometry, links: tuple[str, ...], q4: float, q5: float, q6: float) -> tuple:
    """I, J = (J4, J6), K (2 x 2) of the subsystem at (q4, q6) (scalars)."""
    rel, r4, r6, _, _ = _kinematics(geom, links, np.array([q4]), q5, np.array([q6]))
    i_tot, j, k = 0.0, np.zeros(2), np.zeros((2, 2))
    for n in links:
        m, inertia = geom.mass[n], geom.inertia[n]
        a = (0.0 if n == "L1" else 1.0, 1.0 if n == "L4" else 0.0)  # d phi_n / d (q4, q6)
        r, ra = rel[n][0], (r4[n][0], r6[n][0])
        i_tot += m * (r @ r) + inertia
        for p in range(2):
            j[p] += m * _cross(r, ra[p]) + inertia * a[p]
            for q in range(2):
                k[p, q] += m * (ra[p] @ ra[q]) + inertia * a[p] * a[q]
    return i_tot, j, k


def _reduced(geom: Geometry, links: tuple[str, ...], q4: float, q5: float, q6: float) -> np.ndarray:
    i_tot, j, k = _inertia(geom, links, q4, q5, q6)
    return k - np.outer(j, j) / i_tot


@dataclass(frozen=True, eq=False)
class _TossTable:
    """The stack's I, J4, J6 and reduced inertia M (and its derivatives) on a (q4, q6) grid."""

    q4: np.ndarray
    q6: np.ndarray
    values: np.ndarray  # (10, n4, n6): I, J4, J6, M46, M66, d4 M46, d4 M66, d6 M44, d6 M46, d6 M66

    @classmethod
    def make(cls, geom: Geometry, q4_lo: float, q4_hi: float, q5: float, q6_rest: float) -> _TossTable:
        q4 = np.linspace(q4_lo, q4_hi, TOSS_TABLE_POINTS[0])
        q6 = q6_rest + np.linspace(-TOSS_TABLE_RAD, TOSS_TABLE_RAD, TOSS_TABLE_POINTS[1])
        g4, g6 = np.meshgrid(q4, q6, indexing="ij")
        links = M.LINKS
        rel, r4, r6, _, _ = _kinematics(geom, links, g4.ravel(), q5, g6.ravel())
        a4 = {n: 0.0 if n == "L1" else 1.0 for n in links}
        a6 = {n: 1.0 if n == "L4" else 0.0 for n in links}
        m, inertia = geom.mass, geom.inertia
        i_tot = sum(m[n] * np.sum(rel[n] ** 2, axis=-1) + inertia[n] for n in links)
        j4 = sum(m[n] * _cross(rel[n], r4[n]) + inertia[n] * a4[n] for n in links)
        j6 = sum(m[n] * _cross(rel[n], r6[n]) + inertia[n] * a6[n] for n in links)
        k44 = sum(m[n] * np.sum(r4[n] ** 2, axis=-1) + inertia[n] * a4[n] for n in links)
        k46 = sum(m[n] * np.sum(r4[n] * r6[n], axis=-1) + inertia[n] * a4[n] * a6[n] for n in links)
        k66 = sum(m[n] * np.sum(r6[n] ** 2, axis=-1) + inertia[n] * a6[n] for n in links)
        shape2 = g4.shape
        i_tot, j4, j6 = i_tot.reshape(shape2), j4.reshape(shape2), j6.reshape(shape2)
        m44 = k44.reshape(shape2) - j4 * j4 / i_tot
        m46 = k46.reshape(shape2) - j4 * j6 / i_tot
        m66 = k66.reshape(shape2) - j6 * j6 / i_tot
        d4 = [np.gradient(x, q4, axis=0) for x in (m46, m66)]
        d6 = [np.gradient(x, q6, axis=1) for x in (m44, m46, m66)]
        return cls(q4, q6, np.stack([i_tot, j4, j6, m46, m66, *d4, *d6]))

    def at(self, q4: float, q6: float) -> np.ndarray:
        """Bilinear interpolation of every tabulated term at (q4, q6)."""
        f4 = (q4 - self.q4[0]) / (self.q4[1] - self.q4[0])
        f6 = (q6 - self.q6[0]) / (self.q6[1] - self.q6[0])
        i = min(max(int(f4), 0), self.q4.size - 2)
        k = min(max(int(f6), 0), self.q6.size - 2)
        u, w = f4 - i, f6 - k
        v = self.values
        return ((1 - u) * (1 - w) * v[:, i, k] + u * (1 - w) * v[:, i + 1, k]
                + (1 - u) * w * v[:, i, k + 1] + u * w * v[:, i + 1, k + 1])


TOSS_TABLE_RAD = 0.3
TOSS_TABLE_POINTS = (241, 121)
COAST_TABLE_RAD = 0.6  # AB2's inertia terms are tabulated over q6_rest +- this ...
COAST_TABLE_POINTS = 2401  # ... at this many points (linear interpolation)


def _coast_table(geom: Geometry, q4: float, q5: float, q6_rest: float) -> tuple[np.ndarray, tuple]:
    """AB2's I, J6, m = K66 - J6^2 / I, dm/dq6, dI/dq6 on a q6 grid (q4, q5 frozen at separation)."""
    grid = q6_rest + np.linspace(-COAST_TABLE_RAD, COAST_TABLE_RAD, COAST_TABLE_POINTS)
    pair = M.VEHICLES["AB2"]
    rel, _, r6, _, _ = _kinematics(geom, pair, np.full(grid.shape, q4), q5, grid)
    i_tot = sum(geom.mass[n] * np.sum(rel[n] ** 2, axis=-1) + geom.inertia[n] for n in pair)
    j6 = sum(geom.mass[n] * _cross(rel[n], r6[n]) + (geom.inertia[n] if n == "L4" else 0.0) for n in pair)
    k66 = sum(geom.mass[n] * np.sum(r6[n] ** 2, axis=-1) + (geom.inertia[n] if n == "L4" else 0.0) for n in pair)
    m = k66 - j6**2 / i_tot
    return grid, (i_tot, j6, m, np.gradient(m, grid), np.gradient(i_tot, grid))


def predict(
    stack: Stack,
    profile: VectorProfile,
    t: np.ndarray,
    release_time_s: float,
    physics: Physics,
    *,
    geometry: Geometry,
    rate_offset_rad_s: float = 0.0,
) -> dict[str, np.ndarray]:
    """Body poses (POSE_COLUMNS) at times t [s] (toss clock) with q6 a spring-damper."""
    geom, t = geometry, np.asarray(t, dtype=float)
    k_q6, c_q6 = physics.q6_spring
    q5, q6_rest = stack.q5_rad, stack.q6_rad
    accel, drag = np.asarray(physics.accel_m_s2, dtype=float), physics.drag_per_s
    t_sep = release_time_s + physics.release_delay_s
    out = {c: np.empty_like(t) for c in POSE_COLUMNS}
    full = M.LINKS

    q0 = float(profile.values(np.array([0.0]))[0][0])
    s0 = shape(geom, full, np.array([q0]), q5, q6_rest)
    th0 = stack.theta_rad
    c0 = np.array([stack.x_m, stack.y_m]) + _rot(np.array(th0), s0.com[0])
    rest = t < 0
    out["ab1_x"][rest], out["ab1_y"][rest], out["ab1_theta"][rest] = stack.x_m, stack.y_m, th0
    out["ab2_x"][rest], out["ab2_y"][rest] = c0 + _rot(np.array(th0), s0.rel["L4"][0])
    out["ab2_theta"][rest] = th0 + q0 + q5 + q6_rest

    def torque(q6: float, q6d: float) -> float:
        return -k_q6 * (q6 - q6_rest) - c_q6 * q6d

    q_path = profile.values(np.linspace(0.0, t_sep, 200))[0]
    table = _TossTable.make(geom, float(q_path.min()) - 0.05, float(q_path.max()) + 0.05, q5, q6_rest)

    tj = np.arange(0.0, t_sep + 2 * JOINT_STEP_S, JOINT_STEP_S)
    q4j, q4dj = _values(profile, tj)
    joint = (q4j, q4dj, np.gradient(q4dj, tj))

    def toss_rhs(tt: float, y: np.ndarray) -> list[float]:
        q6, q6d, _ = y
        q4, q4d, q4dd = (np.interp(tt, tj, row) for row in joint)
        i_tot, j4, j6, m46, m66, d4m46, d4m66, d6m44, d6m46, d6m66 = table.at(q4, q6)
        # d/dt (dT/dq6') - dT/dq6 = tau6 with T = qd' M qd / 2, q4 prescribed.
        mdot46 = d4m46 * q4d + d6m46 * q6d
        mdot66 = d4m66 * q4d + d6m66 * q6d
        dt_dq6 = 0.5 * (d6m44 * q4d**2 + 2 * d6m46 * q4d * q6d + d6m66 * q6d**2)
        q6dd = (torque(q6, q6d) - m46 * q4dd - mdot46 * q4d - mdot66 * q6d + dt_dq6) / m66
        return [q6d, q6dd, -(j4 * q4d + j6 * q6d) / i_tot]

    sol = solve_ivp(toss_rhs, (0.0, t_sep), [q6_rest, 0.0, th0], rtol=RTOL, atol=ATOL, dense_output=True)

    def toss_poses(tt: np.ndarray) -> tuple:
        q6, q6d, th = sol.sol(tt)
        q4, q4d = profile.values(tt)
        c, cd = translate(c0, np.zeros(2), tt, accel, drag)
        rel, r4, r6, joints, com = _kinematics(geom, full, q4, q5, q6)
        return q4, q4d, q6, q6d, th, c, cd, rel, r4, r6, joints, com

    toss = (t >= 0) & (t <= t_sep)
    if np.any(toss):
        q4, _, q6, _, th, c, _, rel, *_ = toss_poses(t[toss])
        x1, x4 = c + _rot(th, rel["L1"]), c + _rot(th, rel["L4"])
        out["ab1_x"][toss], out["ab1_y"][toss], out["ab1_theta"][toss] = x1[:, 0], x1[:, 1], th
        out["ab2_x"][toss], out["ab2_y"][toss] = x4[:, 0], x4[:, 1]
        out["ab2_theta"][toss] = th + q4 + q5 + q6
    coast = t > t_sep
    if not np.any(coast):
        return out

    # Separation: the links' velocities (q6 moving too), each vehicle's momentum.
    q4, q4d, q6, q6d, th, c, cd, rel, r4, r6, joints, com = toss_poses(np.array([t_sep]))
    q4, q4d, q6, q6d, th = (float(q4[0]), float(q4d[0]) + rate_offset_rad_s, float(q6[0]), float(q6d[0]),
                            float(th[0]))
    i_tot, j, _ = _inertia(geom, full, q4, q5, q6)
    thd = -float(j @ np.array([q4d, q6d])) / i_tot
    x = {n: c[0] + _rot(np.array(th), rel[n][0]) for n in full}
    v = {n: cd[0] + thd * _perp(_rot(np.array(th), rel[n][0]))
         + _rot(np.array(th), r4[n][0] * q4d + r6[n][0] * q6d) for n in full}
    w = {n: thd + (0.0 if n == "L1" else q4d) + (q6d if n == "L4" else 0.0) for n in full}
    grasp = c[0] + _rot(np.array(th), joints["J23"][0] - com[0])
    ab1, ab2 = momenta(geom, x, v, w, grasp, np.asarray(physics.release_impulse_n_s, dtype=float))
    sep = Separation(t_sep, ab1, ab2, th, th + q4 + q5 + q6, q4)
    tc = t[coast]
    x1, th1 = coast_ab1(geom, profile, sep, tc, q5, q6_rest, accel, drag)
    out["ab1_x"][coast], out["ab1_y"][coast], out["ab1_theta"][coast] = x1[:, 0], x1[:, 1], th1

    # AB2: L3 + L4 about its CoM with the spring; the frame rides on L3 (q4, q5 frozen).
    c2, v2, l2 = ab2
    pair = M.VEHICLES["AB2"]

    grid, tab = _coast_table(geom, q4, q5, q6_rest)

    def coast_rhs(tt: float, y: np.ndarray) -> list[float]:
        q, qd, _ = y
        i0, j0, m0, dm, di = (np.interp(q, grid, col) for col in tab)
        qdd = (torque(q, qd) - 0.5 * dm * qd**2 + l2**2 * di / (2 * i0**2)) / m0
        return [qd, qdd, (l2 - j0 * qd) / i0]

    omega = math.sqrt(k_q6 / max(_reduced(geom, pair, q4, q5, q6)[1, 1], 1e-9))

    def settled(tt: float, y: np.ndarray) -> float:
        return abs(y[0] - q6_eq) + abs(y[1]) / omega - SETTLED_RAD

    i_eq, _, _ = _inertia(geom, pair, q4, q5, q6_rest)
    di_eq = (_inertia(geom, pair, q4, q5, q6_rest + H)[0] - _inertia(geom, pair, q4, q5, q6_rest - H)[0]) / (2 * H)
    q6_eq = q6_rest + l2**2 * di_eq / (2 * i_eq**2 * k_q6)
    settled.terminal = True
    t_end = float(tc[-1])
    ring = solve_ivp(coast_rhs, (t_sep, t_end), [q6, q6d, th], rtol=RTOL, atol=ATOL, dense_output=True,
                     events=[settled])
    t_set = float(ring.t[-1])
    y_set = ring.y[:, -1]
    early = tc <= t_set
    q6c, thv = np.empty_like(tc), np.empty_like(tc)
    if np.any(early):
        yy = ring.sol(tc[early])
        q6c[early], thv[early] = yy[0], yy[2]
    late = ~early
    if np.any(late):
        i_s, j_s, _ = _inertia(geom, pair, q4, q5, float(y_set[0]))
        q6c[late], thv[late] = y_set[0], y_set[2] + (l2 - j_s[1] * y_set[1]) / i_s * (tc[late] - t_set)
    rel2, *_ = _kinematics(geom, pair, np.full(tc.shape, q4), q5, q6c)
    cc, _ = translate(c2, v2, tc - t_sep, accel, drag)
    x4 = cc + _rot(thv, rel2["L4"])
    out["ab2_x"][coast], out["ab2_y"][coast] = x4[:, 0], x4[:, 1]
    out["ab2_theta"][coast] = thv + q4 + q5 + q6c
    return out
