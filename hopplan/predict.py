"""The fast predictor: the vehicles' body poses when the joint motion q4(t) is known (replayed).

The diagnosis fits effects by predicting the recording hundreds of times, so it needs the hop
in milliseconds, not seconds. It is the model of docs/physics.md, as `hopplan.simulate` (the
reference, which checks this module in tests/test_predict.py), with q4 prescribed:

- rest: the stack as it is held before the toss.
- toss: the stack's shape is a function of the joints. No force on the stack makes a torque
  about its CoM (uniform acceleration, drag at the CoM), so its angular momentum stays zero:
  theta1' = -(J4 q4' + J6 q6') / I. The CoM obeys `scenario.translate` from rest. With a rigid
  q6 that is a quadrature along the q4 path; with q6 a spring-damper (`Physics.q6_spring`) the
  base rows and the q6 row of M(q) a + nle = tau give q6'' as well, integrated by CVODES.
- separation: each vehicle takes its links' momentum plus the release impulse (`model.handoff`).
- coast: AB1's angular momentum about its CoM is constant, so theta1' = (l1 - J(q4) q4') / I(q4)
  along the replayed q4; AB2 is one rigid body (constant spin), or L3 + L4 about q6 with its own
  angular momentum l2 and the spring (CVODES).

I(q) = sum m_i |r_i|^2 + I_i and J_k(q) = sum m_i r_i x dr_i/dq_k + I_i dphi_i/dq_k over the
links (r_i: link CoM from the subsystem CoM).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.integrate import cumulative_simpson

from hopplan import model as hm
from hopplan import symbolic
from hopplan.io.recording import POSE_COLUMNS
from hopplan.model import HopModel
from hopplan.scenario import Physics, Stack, VectorProfile, translate

COAST_STEP_S = 0.0025  # grid on which the toss turn and AB1's coast spin are integrated
JOINT_STEP_S = 0.0005  # with a q6 spring, q4, q4', q4'' are read from the profile on this grid
CACHE_SIZE = 64  # shapes kept per model: a fit evaluates the same joint path hundreds of times
TOLERANCES = {"reltol": 1e-7, "abstol": 1e-9, "max_num_steps": 100000}
TOSS_CVODES = {**TOLERANCES, "linear_multistep_method": "adams", "nonlinear_solver_iteration": "functional"}
COAST_CVODES = TOLERANCES  # BDF: once a stiff spring's ringing has died out, long steps


def rotate(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 2) by angles theta (...) [rad]."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _perp(v: np.ndarray) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


@dataclass(frozen=True, eq=False)
class Shape:
    """A chain of links seen from its CoM, its root link at the origin at angle zero, over N samples
    (`symbolic.shape_function`, generated from the Pinocchio model): vectors in the root frame."""

    rel: dict[str, np.ndarray]  # link -> its CoM from the chain's CoM (N, 2) [m]
    d: dict[str, dict[str, np.ndarray]]  # joint (q4, q6) -> link -> d rel / d joint (N, 2) [m/rad]
    com: np.ndarray  # the chain's CoM (N, 2) [m]
    inertia: np.ndarray  # I about the CoM (N,) [kg m^2]
    coupling: dict[str, np.ndarray]  # joint (q4, q6) -> J, its share of L_G per unit rate (N,) [kg m^2]


def shape(model: HopModel, links: Sequence[str], *joints: np.ndarray | float, cached: bool = True) -> Shape:
    """The chain `links` at the angles of its joints (one array or number each, in chain order:
    q4, q5, q6 for the stack, q4 for AB1, q6 for AB2); kept on the model (an LRU) if `cached`."""
    links = tuple(links)
    x = np.vstack([np.atleast_1d(a) for a in np.broadcast_arrays(*[np.asarray(j, dtype=float) for j in joints])])
    if not cached:
        return _shape(model, links, x)
    return model.cached(("predict.shape", links, x.shape, x.tobytes()), lambda: _shape(model, links, x), CACHE_SIZE)


def _shape(model: HopModel, links: tuple[str, ...], x: np.ndarray) -> Shape:
    out = symbolic.shape_function(model, links)(x)
    n = len(links)
    moving = [j for j in hm.inner_joints(links) if j in symbolic.SHAPE_JOINTS]
    rel = {name: out[2 * k:2 * k + 2].T for k, name in enumerate(links)}
    d, k0 = {}, 2 * n
    for j in moving:
        d[j] = {name: out[k0 + 2 * k:k0 + 2 * k + 2].T for k, name in enumerate(links)}
        k0 += 2 * n
    coupling = {j: out[k0 + 3 + i] for i, j in enumerate(moving)}
    return Shape(rel, d, out[k0:k0 + 2].T, out[k0 + 2], coupling)


def _memo(profile: VectorProfile, key: tuple, make):
    """`make()` kept in the profile's own cache (a Replay has one), else made afresh."""
    cache = getattr(profile, "cache", None)
    if cache is None:
        return make()
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = cache[key] = make()
    if len(cache) > CACHE_SIZE:
        cache.popitem(last=False)
    return value


def _values(profile: VectorProfile, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.ascontiguousarray(t, dtype=float)
    return _memo(profile, (t.shape, t.tobytes()), lambda: profile.values(t))


def _grid(a: float, b: float) -> np.ndarray:
    """Integration grid from a to b: fixed COAST_STEP_S steps on the clock (so that moving an end
    moves no other point and a fit's finite differences stay smooth), then the end itself."""
    inner = np.arange(np.ceil(a / COAST_STEP_S + 1e-9), np.floor(b / COAST_STEP_S - 1e-9) + 1) * COAST_STEP_S
    return np.concatenate([[a], inner[(inner > a) & (inner < b)], [b]]) if b > a else np.array([a, a + 1e-9])


@dataclass(frozen=True)
class Separation:
    """Each vehicle's momentum when they part, and the joints and body angles then."""

    time_s: float
    ab1: hm.VehicleMomentum
    ab2: hm.VehicleMomentum
    theta1: float  # L1 angle [rad]
    q4: float
    q6: float
    q6_rate: float


@dataclass(frozen=True)
class _Toss:
    """The toss at times tt: q4, q4', q6, q6', L1's angle (N,) and the stack's CoM, its velocity (N, 2)."""

    q4: np.ndarray
    q4d: np.ndarray
    q6: np.ndarray
    q6d: np.ndarray
    theta: np.ndarray
    com: np.ndarray
    com_velocity: np.ndarray


def _refuse(physics: Physics) -> None:
    """The Physics fields this predictor does not model: a clear error instead of a silent omission."""
    if physics.grasp_spring is not None:
        raise ValueError("the fast predictor models a rigid grasp q5; simulate a grasp_spring with "
                         "hopplan.simulate")


def predict(
    model: HopModel,
    stack: Stack,
    profile: VectorProfile,
    t: np.ndarray,
    release_time_s: float,
    physics: Physics | None = None,
    *,
    rate_offset_rad_s: float = 0.0,
    ringing_offset: tuple[float, float] = (0.0, 0.0),
) -> dict[str, np.ndarray]:
    """Body poses (POSE_COLUMNS) at times t [s] (t = 0: toss start; t < 0: the stack at rest).

    `profile` gives q4 on the toss clock. `rate_offset_rad_s` is added to q4's rate where the
    vehicles' momenta are taken at separation (the encoder's rate is the least certain number of
    a replay; the diagnosis fits it as a nuisance). With a q6 spring, `ringing_offset` (q6 [rad],
    q6' [rad/s]) is added to AB2's q6 state after separation, its momentum unchanged: the
    ringing's phase hangs on the last milliseconds of the joint's release transient, which a
    replayed (smoothed) joint does not give exactly.
    """
    physics = physics or Physics()
    _refuse(physics)
    t = np.asarray(t, dtype=float)
    q5, th0 = stack.q5_rad, stack.theta_rad
    t_sep = release_time_s + physics.release_delay_s
    out = {c: np.empty_like(t) for c in POSE_COLUMNS}

    # Rest: the stack as it was held before the toss.
    q0 = float(_values(profile, np.array([0.0]))[0][0])
    s0 = shape(model, hm.LINKS, np.array([q0]), q5, stack.q6_rad)
    c0 = np.array([stack.x_m, stack.y_m]) + rotate(np.array(th0), s0.com[0])
    rest = t < 0
    out["ab1_x"][rest], out["ab1_y"][rest], out["ab1_theta"][rest] = stack.x_m, stack.y_m, th0
    out["ab2_x"][rest], out["ab2_y"][rest] = c0 + rotate(np.array(th0), s0.rel["L4"][0])
    out["ab2_theta"][rest] = th0 + q0 + q5 + stack.q6_rad

    toss, coast = (t >= 0) & (t <= t_sep), t > t_sep
    if not np.any(toss | coast):
        return out
    # The toss at its samples and, if the coast is asked for, at separation.
    tout = np.append(t[toss & (t < t_sep)], t_sep) if np.any(coast) else t[toss]
    path = (_compliant_toss if physics.q6_spring else _rigid_toss)(model, stack, profile, physics, t_sep, tout, c0)
    if np.any(toss):
        n = int(np.sum(toss))
        q6 = path.q6[:n] if physics.q6_spring else stack.q6_rad
        sh = shape(model, hm.LINKS, path.q4[:n], q5, q6, cached=physics.q6_spring is None)
        th = path.theta[:n]
        x1 = path.com[:n] + rotate(th, sh.rel["L1"])
        x4 = path.com[:n] + rotate(th, sh.rel["L4"])
        out["ab1_x"][toss], out["ab1_y"][toss], out["ab1_theta"][toss] = x1[:, 0], x1[:, 1], th
        out["ab2_x"][toss], out["ab2_y"][toss] = x4[:, 0], x4[:, 1]
        out["ab2_theta"][toss] = th + path.q4[:n] + q5 + q6
    if not np.any(coast):
        return out

    sep = _separate(model, path, t_sep, q5, rate_offset_rad_s, physics)
    tc = t[coast]
    x1, th1 = _coast_ab1(model, profile, sep, tc, physics)
    out["ab1_x"][coast], out["ab1_y"][coast], out["ab1_theta"][coast] = x1[:, 0], x1[:, 1], th1
    # AB2 (L3 + L4): L3's angle and q6 along the coast.
    ab2 = hm.VEHICLES["AB2"]
    if physics.q6_spring:
        q6c, th3 = _compliant_coast_ab2(model, sep, tc, q5, stack.q6_rad, physics, ringing_offset)
        sh2 = shape(model, ab2, q6c, cached=False)
    else:
        sh2 = shape(model, ab2, sep.q6)
        w2 = sep.ab2.spin_momentum / float(sh2.inertia[0])
        q6c, th3 = np.full(tc.shape, sep.q6), sep.theta1 + sep.q4 + q5 + w2 * (tc - t_sep)
    cc, _ = translate(sep.ab2.com, sep.ab2.velocity, tc - t_sep, physics, "AB2")
    x4 = cc + rotate(th3, sh2.rel["L4"])
    out["ab2_x"][coast], out["ab2_y"][coast] = x4[:, 0], x4[:, 1]
    out["ab2_theta"][coast] = th3 + q6c
    return out


def _rigid_toss(model: HopModel, stack: Stack, profile: VectorProfile, physics: Physics, t_sep: float,
                tout: np.ndarray, c0: np.ndarray) -> _Toss:
    """The toss with q6 rigid: L1's turn is a quadrature of -J4/I along the q4 path."""
    q5, q6 = stack.q5_rad, stack.q6_rad
    grid = _grid(0.0, t_sep)
    qg, qdg = _values(profile, grid)
    sg = shape(model, hm.LINKS, qg, q5, q6)
    dth = cumulative_simpson(-sg.coupling["q4"] / sg.inertia * qdg, x=grid, initial=0.0)
    q4, q4d = _values(profile, tout)
    c, cd = translate(c0, np.zeros(2), tout, physics, "stack")
    return _Toss(q4, q4d, np.full(tout.shape, q6), np.zeros(tout.shape), stack.theta_rad + np.interp(tout, grid, dth),
                 c, cd)


def _separate(model: HopModel, path: _Toss, t_sep: float, q5: float, rate_offset: float,
              physics: Physics) -> Separation:
    """Each link's state at separation from the toss's last sample (q4's rate + `rate_offset`), then
    the hand-off (`model.handoff`)."""
    q4, q4d, q6, q6d = float(path.q4[-1]), float(path.q4d[-1]) + rate_offset, float(path.q6[-1]), float(path.q6d[-1])
    th, c, cd = float(path.theta[-1]), path.com[-1], path.com_velocity[-1]
    sh = shape(model, hm.LINKS, q4, q5, q6, cached=False)
    thd = -(float(sh.coupling["q4"][0]) * q4d + float(sh.coupling["q6"][0]) * q6d) / float(sh.inertia[0])
    phi = {"L1": 0.0, "L2": q4, "L3": q4 + q5, "L4": q4 + q5 + q6}
    rates = {"L1": 0.0, "L2": q4d, "L3": q4d, "L4": q4d + q6d}
    links = {}
    for n in hm.LINKS:
        r = rotate(np.array(th), sh.rel[n][0])
        v = cd + thd * _perp(r) + rotate(np.array(th), sh.d["q4"][n][0] * q4d + sh.d["q6"][n][0] * q6d)
        links[n] = (*(c + r), th + phi[n], *v, thd + rates[n])
    grasp = np.array(links["L2"][:2]) + rotate(np.array(links["L2"][2]), model.anchors["L2"][1])
    momenta = hm.handoff(model, links, physics.release_impulse_n_s, grasp)
    return Separation(t_sep, momenta["AB1"], momenta["AB2"], th, q4, q6, q6d)


def _coast_ab1(model: HopModel, profile: VectorProfile, sep: Separation, tc: np.ndarray,
               physics: Physics) -> tuple[np.ndarray, np.ndarray]:
    """AB1 (L1 + L2) after separation, q4 replayed, its angular momentum about its CoM constant:
    L1's position (N, 2) and angle (N,) at times tc."""
    ab1 = hm.VEHICLES["AB1"]
    tg = _grid(sep.time_s, float(tc[-1]))
    qg, qdg = _values(profile, tg)
    sh1 = shape(model, ab1, qg)
    th1 = sep.theta1 + cumulative_simpson((sep.ab1.spin_momentum - sh1.coupling["q4"] * qdg) / sh1.inertia, x=tg,
                                          initial=0.0)
    qc, _ = _values(profile, tc)
    shc = shape(model, ab1, qc)
    thc = np.interp(tc, tg, th1)
    cc, _ = translate(sep.ab1.com, sep.ab1.velocity, tc - sep.time_s, physics, "AB1")
    return cc + rotate(thc, shc.rel["L1"]), thc


# --------------------------------------------------------------------------- the compliant q6


def _dynamics(model: HopModel, q5: float) -> tuple[ca.Function, ca.Function]:
    """q6'' and the root's spin from the model's chains, as CasADi functions (kept on the model):

      toss(q4, q4', q4'', q6, q6', tau6) -> (q6'', theta1')   stack at zero momentum, q4 prescribed
      coast(q6, q6', l2, tau6) -> (q6'', theta3')             AB2, angular momentum l2 about its CoM
    """
    return model.cached(("predict.dynamics", q5), lambda: _make_dynamics(model, q5))


def _make_dynamics(model: HopModel, q5: float) -> tuple[ca.Function, ca.Function]:
    q4, q4d, q4dd, q6, q6d, l2, tau6 = (ca.SX.sym(n) for n in ("q4", "q4d", "q4dd", "q6", "q6d", "l2", "tau6"))
    stack = symbolic.symbolic(model, hm.LINKS, ("q4", "q6"), {"q5": q5})
    q = ca.vertcat(0, 0, 0, q4, q6)  # the dynamics do not depend on the root's pose
    v = ca.vertcat(symbolic.root_velocity(stack, q, ca.vertcat(q4d, q6d)), q4d, q6d)
    Mq, nle = stack.mass_matrix(q), stack.nle(q, v)
    free = [0, 1, 2, 4]  # root and q6 rows; q4's torque is whatever the prescribed q4'' takes
    a = ca.solve(Mq[free, free], ca.vertcat(0, 0, 0, tau6) - nle[free] - Mq[free, 3] * q4dd)
    toss = ca.Function("toss", [q4, q4d, q4dd, q6, q6d, tau6], [a[3], v[2]])

    ab2 = symbolic.symbolic(model, hm.VEHICLES["AB2"], ("q6",))
    q = ca.vertcat(0, 0, 0, q6)
    v = ca.vertcat(symbolic.root_velocity(ab2, q, q6d, l2), q6d)
    a = ab2.aba(q, v, ca.vertcat(0, 0, 0, tau6))
    coast = ca.Function("coast", [q6, q6d, l2, tau6], [a[3], v[2]])
    return toss, coast


def _spring(p: ca.SX, y: ca.SX) -> ca.SX:
    """tau6 of the spring-damper, p = (k, c, q6_rest, ...), y = (q6, q6', ...)."""
    return -p[0] * (y[0] - p[2]) - p[1] * y[1]


def _joint(profile: VectorProfile, t_end: float) -> ca.Function:
    """q4, q4', q4'' on [0, t_end] as a CasADi interpolant (linear on JOINT_STEP_S)."""

    def make() -> ca.Function:
        tj = np.arange(0.0, t_end + 2 * JOINT_STEP_S, JOINT_STEP_S)
        q, qd = _values(profile, tj)
        return ca.interpolant("q4", "linear", [tj], np.column_stack([q, qd, np.gradient(qd, tj)]).ravel())

    return _memo(profile, ("predict.joint", t_end), make)


def _run(solver: ca.Function, y0: list[float], p: list[float]) -> np.ndarray:
    """A solver's states (3, len(tout))."""
    return np.array(solver(x0=y0, p=p)["xf"]).reshape(3, -1)


def _compliant_toss(model: HopModel, stack: Stack, profile: VectorProfile, physics: Physics, t_sep: float,
                    tout: np.ndarray, c0: np.ndarray) -> _Toss:
    """The toss with q6 a spring-damper: y = (q6, q6', theta1) by CVODES (a fit's finite differences
    in what acts at separation or after reuse it: kept on the profile)."""
    q5, q6_rest = stack.q5_rad, stack.q6_rad
    (k, c), toss_dyn = physics.q6_spring, _dynamics(model, q5)[0]
    key = (model, q5, t_sep, tout.tobytes())

    def solver() -> ca.Function:
        joint = _joint(profile, t_sep)
        tt, y, p = ca.SX.sym("t"), ca.SX.sym("y", 3), ca.SX.sym("p", 3)
        q4, q4d, q4dd = ca.vertsplit(joint(tt))
        q6dd, th1d = toss_dyn(q4, q4d, q4dd, y[0], y[1], _spring(p, y))
        ode = {"t": tt, "x": y, "p": p, "ode": ca.vertcat(y[1], q6dd, th1d)}
        return ca.integrator("toss", "cvodes", ode, 0.0, tout, TOSS_CVODES)

    run = _memo(profile, ("predict.toss", *key), solver)
    q6, q6d, th = _memo(profile, ("predict.toss.y", *key, q6_rest, stack.theta_rad, k, c),
                        lambda: _run(run, [q6_rest, 0.0, stack.theta_rad], [k, c, q6_rest]))
    q4, q4d = profile.values(tout)
    com, cd = translate(c0, np.zeros(2), tout, physics, "stack")
    return _Toss(q4, q4d, q6, q6d, th, com, cd)


def _compliant_coast_ab2(model: HopModel, sep: Separation, tc: np.ndarray, q5: float, q6_rest: float,
                         physics: Physics, ringing_offset: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """AB2 (L3 + L4) after separation with q6 a spring-damper: q6 and L3's angle at times tc (CVODES)."""
    coast_dyn = _dynamics(model, q5)[1]

    def solver() -> ca.Function:
        y, p = ca.SX.sym("y", 3), ca.SX.sym("p", 4)
        q6dd, th3d = coast_dyn(y[0], y[1], p[3], _spring(p, y))
        ode = {"x": y, "p": p, "ode": ca.vertcat(y[1], q6dd, th3d)}
        return ca.integrator("coast", "cvodes", ode, sep.time_s, tc, COAST_CVODES)

    run = model.cached(("predict.coast", q5, sep.time_s, tc.tobytes()), solver, CACHE_SIZE)
    k, c = physics.q6_spring
    y0 = [sep.q6 + ringing_offset[0], sep.q6_rate + ringing_offset[1], sep.theta1 + sep.q4 + q5]
    q6c, _, th3 = _run(run, y0, [k, c, q6_rest, sep.ab2.spin_momentum])
    return q6c, th3
