"""Fast prediction with a compliant passive joint: q6 a torsional spring-damper (coupling_compliance).

Same model as fastsim (q4 replayed, q5 rigid, momentum from the links), but q6 moves:

- toss: the stack keeps zero momentum (no force on it makes a torque about its CoM), which
  fixes L1's velocity from (q4', q6'); with q4'' prescribed, the base rows and the q6 row of
  M(q) a + nle = tau (tau6 = -k (q6 - q6_rest) - c q6') give q6'' and theta1'.
- coast: AB1 as in fastsim. AB2 (L3 + L4) keeps its angular momentum l2 about its CoM, which
  fixes L3's velocity from q6'; its forward dynamics give q6'', theta3'.

M, nle and the momentum are CasADi expressions of the Pinocchio model (symbolic.build), so the
geometry is the model's; both phases are three-state ODEs integrated by CVODES in compiled code
(a ringing spring needs thousands of steps). The reference is simulate.simulate with
Physics(q6_spring=...); tests/test_diagnose.py compares the two.
"""

from __future__ import annotations

import functools
from collections import OrderedDict

import casadi as ca
import numpy as np

from hopplan import model as M
from hopplan import symbolic
from hopplan.fastsim import (
    POSE_COLUMNS,
    Geometry,
    Separation,
    VectorProfile,
    _memo,
    _perp,
    _rot,
    _values,
    coast_ab1,
    momenta,
    shape,
    translate,
)
from hopplan.problem import Problem
from hopplan.simulate import Physics, Stack

TOLERANCES = {"reltol": 1e-7, "abstol": 1e-9, "max_num_steps": 100000}
TOSS = {**TOLERANCES, "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}  # non-stiff
COAST = TOLERANCES  # BDF: once a stiff spring's ringing has died out, long steps
JOINT_STEP_S = 0.0005  # q4, q4', q4'' are read from the profile on this grid (interpolated between)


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


@functools.lru_cache(maxsize=8)
def _dynamics(problem_json: str, q5: float) -> tuple[ca.Function, ca.Function]:
    """q6'' and the root's spin from the model, as CasADi functions:

      toss(q4, q4', q4'', q6, q6', tau6) -> (q6'', theta1')   stack at zero momentum, q4 prescribed
      coast(q6, q6', l2, tau6) -> (q6'', theta3')             AB2, angular momentum l2 about its CoM
    """
    problem = Problem.model_validate_json(problem_json)
    q4, q4d, q4dd, q6, q6d, l2, tau6 = (ca.SX.sym(n) for n in ("q4", "q4d", "q4dd", "q6", "q6d", "l2", "tau6"))
    vb = ca.SX.sym("vb", 3)

    def root_velocity(chain: symbolic.ChainSymbolic, q: ca.SX, rates: ca.SX, spin_momentum: ca.SX) -> ca.SX:
        """The root velocity giving zero linear momentum and angular momentum `spin_momentum`."""
        p, L = chain.momentum(q, ca.vertcat(vb, rates))
        h = ca.vertcat(p, L - spin_momentum)  # linear in vb
        return -ca.solve(ca.jacobian(h, vb), ca.substitute(h, vb, ca.SX.zeros(3)))

    stack = symbolic.build(M.chain(problem, M.LINKS, ("q4", "q6"), {"q5": q5}))
    q = ca.vertcat(0, 0, 0, q4, q6)  # the dynamics do not depend on the root's pose
    v = ca.vertcat(root_velocity(stack, q, ca.vertcat(q4d, q6d), 0), q4d, q6d)
    Mq, nle = stack.mass_matrix(q), stack.nle(q, v)
    free = [0, 1, 2, 4]  # root and q6 rows; q4's torque is whatever the prescribed q4'' takes
    a = ca.solve(Mq[free, free], ca.vertcat(0, 0, 0, tau6) - nle[free] - Mq[free, 3] * q4dd)
    toss = ca.Function("toss", [q4, q4d, q4dd, q6, q6d, tau6], [a[3], v[2]])

    ab2 = symbolic.build(M.chain(problem, M.VEHICLES["AB2"], ("q6",)))
    q = ca.vertcat(0, 0, 0, q6)
    v = ca.vertcat(root_velocity(ab2, q, q6d, l2), q6d)
    a = ab2.aba(q, v, ca.vertcat(0, 0, 0, tau6))
    coast = ca.Function("coast", [q6, q6d, l2, tau6], [a[3], v[2]])
    return toss, coast


def _spring(p: ca.SX, y: ca.SX) -> ca.SX:
    """tau6 of the spring-damper, p = (k, c, q6_rest, ...), y = (q6, q6', ...)."""
    return -p[0] * (y[0] - p[2]) - p[1] * y[1]


def _toss_solver(dynamics: ca.Function, joint: ca.Function, tout: np.ndarray) -> ca.Function:
    """CVODES on the toss: y = (q6, q6', theta1) at times tout from y0 at 0; p = (k, c, q6_rest)."""
    t, y, p = ca.SX.sym("t"), ca.SX.sym("y", 3), ca.SX.sym("p", 3)
    q4, q4d, q4dd = ca.vertsplit(joint(t))
    q6dd, th1d = dynamics(q4, q4d, q4dd, y[0], y[1], _spring(p, y))
    return ca.integrator("toss", "cvodes", {"t": t, "x": y, "p": p, "ode": ca.vertcat(y[1], q6dd, th1d)}, 0.0,
                         tout, TOSS)


def _coast_solver(dynamics: ca.Function, t0: float, tout: np.ndarray) -> ca.Function:
    """CVODES on AB2's coast: y = (q6, q6', theta3) at times tout from y0 at t0; p = (k, c, q6_rest, l2)."""
    y, p = ca.SX.sym("y", 3), ca.SX.sym("p", 4)
    q6dd, th3d = dynamics(y[0], y[1], p[3], _spring(p, y))
    return ca.integrator("coast", "cvodes", {"x": y, "p": p, "ode": ca.vertcat(y[1], q6dd, th3d)}, t0, tout, COAST)


def _run(solver: ca.Function, y0: list[float], p: list[float]) -> np.ndarray:
    """A solver's states (3, len(tout))."""
    return np.array(solver(x0=y0, p=p)["xf"]).reshape(3, -1)


SOLVERS: OrderedDict = OrderedDict()  # coast solvers (a fit asks for the same times again and again)


def _joint(profile: VectorProfile, t_end: float) -> ca.Function:
    """q4, q4', q4'' on [0, t_end] as a CasADi interpolant (linear on JOINT_STEP_S)."""

    def make() -> ca.Function:
        tj = np.arange(0.0, t_end + 2 * JOINT_STEP_S, JOINT_STEP_S)
        q, qd = _values(profile, tj)
        return ca.interpolant("q4", "linear", [tj], np.column_stack([q, qd, np.gradient(qd, tj)]).ravel())

    return _memo(getattr(profile, "cache", None), ("flexsim.joint", t_end), make)


def predict(
    problem: Problem,
    stack: Stack,
    profile: VectorProfile,
    t: np.ndarray,
    release_time_s: float,
    physics: Physics,
    *,
    geometry: Geometry,
    rate_offset_rad_s: float = 0.0,
    ringing_offset: tuple[float, float] = (0.0, 0.0),
) -> dict[str, np.ndarray]:
    """Body poses (POSE_COLUMNS) at times t [s] (toss clock) with q6 a spring-damper.

    `rate_offset_rad_s` is added to q4's rate where the momenta are taken at separation (as in
    fastsim); `ringing_offset` (q6 [rad], q6' [rad/s]) to AB2's q6 state after separation, its
    momentum unchanged: the ringing's phase and amplitude hang on the last milliseconds of the
    joint's release transient, which a replayed (smoothed) joint does not give exactly."""
    geom, t = geometry, np.asarray(t, dtype=float)
    k_q6, c_q6 = physics.q6_spring
    q5, q6_rest = stack.q5_rad, stack.q6_rad
    accel, drag = np.asarray(physics.accel_m_s2, dtype=float), physics.drag_per_s
    t_sep = release_time_s + physics.release_delay_s
    model_key = (problem.model_dump_json(), q5)
    toss_dyn, coast_dyn = _dynamics(*model_key)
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

    # Toss: y = (q6, q6', theta1) at the toss samples and, if the coast is asked for, at separation.
    toss, coast = (t >= 0) & (t <= t_sep), t > t_sep
    if not np.any(toss | coast):
        return out
    tout = np.append(t[toss & (t < t_sep)], t_sep) if np.any(coast) else t[toss]
    cache = getattr(profile, "cache", None)
    toss_key = (*model_key, t_sep, tout.tobytes())
    joint = _joint(profile, t_sep)
    solver = _memo(cache, ("flexsim.toss", *toss_key), lambda: _toss_solver(toss_dyn, joint, tout))
    # A fit's finite differences in what acts at separation or after reuse the toss.
    ys = _memo(cache, ("flexsim.toss.y", *toss_key, q6_rest, th0, k_q6, c_q6),
                 lambda: _run(solver, [q6_rest, 0.0, th0], [k_q6, c_q6, q6_rest]))

    def toss_poses(tt: np.ndarray, ys: np.ndarray) -> tuple:
        q6, q6d, th = ys
        q4, q4d = profile.values(tt)
        c, cd = translate(c0, np.zeros(2), tt, accel, drag)
        rel, r4, r6, joints, com = _kinematics(geom, full, q4, q5, q6)
        return q4, q4d, q6, q6d, th, c, cd, rel, r4, r6, joints, com

    if np.any(toss):
        n = int(np.sum(toss))
        q4, _, q6, _, th, c, _, rel, *_ = toss_poses(t[toss], ys[:, :n])
        x1, x4 = c + _rot(th, rel["L1"]), c + _rot(th, rel["L4"])
        out["ab1_x"][toss], out["ab1_y"][toss], out["ab1_theta"][toss] = x1[:, 0], x1[:, 1], th
        out["ab2_x"][toss], out["ab2_y"][toss] = x4[:, 0], x4[:, 1]
        out["ab2_theta"][toss] = th + q4 + q5 + q6
    if not np.any(coast):
        return out

    # Separation: the links' velocities (q6 moving too), each vehicle's momentum.
    q4, q4d, q6, q6d, th, c, cd, rel, r4, r6, joints, com = toss_poses(np.array([t_sep]), ys[:, -1:])
    q4, q4d, q6, q6d, th = (float(q4[0]), float(q4d[0]) + rate_offset_rad_s, float(q6[0]), float(q6d[0]),
                            float(th[0]))
    thd = float(toss_dyn(q4, q4d, 0.0, q6, q6d, 0.0)[1])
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

    # AB2: y = (q6, q6', theta3) with L3 + L4 about their CoM; q4, q5 stay as they were at separation.
    c2, v2, l2 = ab2
    solver = _memo(SOLVERS, (*model_key, t_sep, tc.tobytes()), lambda: _coast_solver(coast_dyn, t_sep, tc))
    q6c, _, th3 = _run(solver, [q6 + ringing_offset[0], q6d + ringing_offset[1], th + q4 + q5],
                       [k_q6, c_q6, q6_rest, l2])
    rel2, *_ = _kinematics(geom, M.VEHICLES["AB2"], np.full(tc.shape, q4), q5, q6c)
    cc, _ = translate(c2, v2, tc - t_sep, accel, drag)
    x4 = cc + _rot(th3 - q4 - q5, rel2["L4"])
    out["ab2_x"][coast], out["ab2_y"][coast] = x4[:, 0], x4[:, 1]
    out["ab2_theta"][coast] = th3 + q6c
    return out
