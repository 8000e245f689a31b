"""Fast prediction of the vehicles' motion when the joint motion q4(t) is known (replayed).

The diagnosis fits effects by simulating the recording hundreds of times, so it
needs the hop in milliseconds, not seconds. With q4 prescribed and q5, q6 rigid
the hop has closed forms (PHYSICS.md, same model as simulate.py):

- toss: the stack's shape is a function of q4 alone. No force acting on the
  stack makes a torque about its CoM (uniform acceleration, drag at the CoM),
  so its angular momentum stays zero and the root angle is a function of q4:
  dtheta = -J(q4)/I(q4) dq4. The CoM obeys c'' = a - k c' from rest.
- release: each vehicle takes its links' momentum (plus the release impulse).
- coast: AB2 is one rigid body (constant spin); AB1's angular momentum about its
  CoM is constant, so theta1' = (L - J1(q4) q4') / I1(q4) along the replayed q4.

I(q) = sum m_i |r_i|^2 + I_i and J(q) = sum m_i r_i x r_i' + I_i dphi_i/dq over
the links (r_i: link CoM from the subsystem CoM), from the model's anchors
(model.anchors: the one source of geometry). The reference is simulate.simulate;
tests/test_diagnose.py checks this against it.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.integrate import cumulative_simpson

from hopplan import model as M
from hopplan.problem import Problem
from hopplan.simulate import Physics, Stack

COAST_STEP_S = 0.0025  # grid on which AB1's coast spin is integrated
POSE_COLUMNS = ("ab1_x", "ab1_y", "ab1_theta", "ab2_x", "ab2_y", "ab2_theta")


class VectorProfile(Protocol):
    """A joint motion that can be evaluated on arrays of times: (q [rad], qd [rad/s])."""

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...


def _rot(theta: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 2) by angles theta (...)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _perp(v: np.ndarray) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


@dataclass(frozen=True, eq=False)
class Geometry:
    """Masses, inertias and joint anchors of the four links (from the problem via model.anchors)."""

    mass: dict[str, float]
    inertia: dict[str, float]
    anchors: dict[str, tuple[np.ndarray | None, np.ndarray | None]]
    cache: OrderedDict = field(default_factory=OrderedDict, repr=False)  # shapes already computed

    @classmethod
    def from_problem(cls, problem: Problem) -> Geometry:
        links = problem.links
        return cls({n: getattr(links, n).mass_kg for n in M.LINKS},
                   {n: getattr(links, n).inertia_kg_m2 for n in M.LINKS}, M.anchors(problem))

    def links(self, q4: np.ndarray, q5: float, q6: float) -> tuple[dict, dict, dict]:
        """Link CoMs (N, 2), link angles (N,) and joints J12, J23, J34 (N, 2) in the L1 frame."""
        q4 = np.asarray(q4, dtype=float)
        a = self.anchors
        phi = {"L1": np.zeros_like(q4), "L2": q4, "L3": q4 + q5, "L4": q4 + q5 + q6}
        j12 = np.broadcast_to(a["L1"][1], (*q4.shape, 2))
        p2 = j12 - _rot(phi["L2"], np.broadcast_to(a["L2"][0], (*q4.shape, 2)))
        j23 = p2 + _rot(phi["L2"], np.broadcast_to(a["L2"][1], (*q4.shape, 2)))
        p3 = j23 - _rot(phi["L3"], np.broadcast_to(a["L3"][0], (*q4.shape, 2)))
        j34 = p3 + _rot(phi["L3"], np.broadcast_to(a["L3"][1], (*q4.shape, 2)))
        p4 = j34 - _rot(phi["L4"], np.broadcast_to(a["L4"][0], (*q4.shape, 2)))
        pos = {"L1": np.zeros((*q4.shape, 2)), "L2": p2, "L3": p3, "L4": p4}
        return pos, phi, {"J12": j12, "J23": j23, "J34": j34}


@dataclass(frozen=True, eq=False)
class Shape:
    """A set of links seen from their common CoM, as functions of q4 (arrays over N samples)."""

    com: np.ndarray  # (N, 2) subsystem CoM in the L1 frame
    rel: dict[str, np.ndarray]  # link CoM from the subsystem CoM, (N, 2), L1 frame
    drel: dict[str, np.ndarray]  # d rel / d q4
    inertia: np.ndarray  # I(q4) about the CoM [kg m^2]
    coupling: np.ndarray  # J(q4) [kg m^2]
    mass: float


CACHE_SIZE = 64


def _memo(cache: OrderedDict | None, key: tuple, make: Callable[[], object]) -> object:
    """A small LRU cache: a fit evaluates the same joint path at the same times hundreds of times
    (no cache: made afresh)."""
    if cache is None:
        return make()
    if key in cache:
        cache.move_to_end(key)
        return cache[key]
    value = make()
    cache[key] = value
    if len(cache) > CACHE_SIZE:
        cache.popitem(last=False)
    return value


def shape(geom: Geometry, links: Sequence[str], q4: np.ndarray, q5: float, q6: float) -> Shape:
    """The subsystem `links` at joint angles q4 (array), q5, q6 (rigid); cached per geometry."""
    q4 = np.ascontiguousarray(q4, dtype=float)
    key = (tuple(links), q5, q6, q4.shape, q4.tobytes())
    return _memo(geom.cache, key, lambda: _shape(geom, links, q4, q5, q6))


def _shape(geom: Geometry, links: Sequence[str], q4: np.ndarray, q5: float, q6: float) -> Shape:
    pos, _, joints = geom.links(q4, q5, q6)
    m = {n: geom.mass[n] for n in links}
    mass = sum(m.values())
    dpos = {n: (np.zeros_like(pos[n]) if n == "L1" else _perp(pos[n] - joints["J12"])) for n in links}
    com = sum(m[n] * pos[n] for n in links) / mass
    dcom = sum(m[n] * dpos[n] for n in links) / mass
    rel = {n: pos[n] - com for n in links}
    drel = {n: dpos[n] - dcom for n in links}
    inertia = sum(m[n] * np.sum(rel[n] ** 2, axis=-1) + geom.inertia[n] for n in links)
    coupling = sum(m[n] * _cross(rel[n], drel[n]) + (0.0 if n == "L1" else geom.inertia[n]) for n in links)
    return Shape(com, rel, drel, inertia, coupling, mass)


def translate(x0: np.ndarray, v0: np.ndarray, tau: np.ndarray, accel: np.ndarray,
              drag: float) -> tuple[np.ndarray, np.ndarray]:
    """CoM position and velocity tau [s] after (x0, v0) under x'' = accel - drag x' (closed form)."""
    tau = np.asarray(tau, dtype=float)[:, None]
    k = drag
    if k * max(float(np.max(tau, initial=0.0)), 1e-12) < 1e-6:
        e1 = tau - k * tau**2 / 2  # (1 - exp(-k tau)) / k
        e2 = tau**2 / 2 - k * tau**3 / 6  # (tau - e1) / k
    else:
        e1 = -np.expm1(-k * tau) / k
        e2 = (tau - e1) / k
    x = x0 + v0 * e1 + accel * e2
    v = v0 * np.exp(-k * tau) + accel * e1
    return x, v


@dataclass(frozen=True)
class Separation:
    """Each vehicle's CoM position, velocity and angular momentum about its CoM when they part."""

    time_s: float
    ab1: tuple[np.ndarray, np.ndarray, float]
    ab2: tuple[np.ndarray, np.ndarray, float]
    theta1: float  # L1 angle
    theta4: float  # L4 angle
    q4: float


def _grid(a: float, b: float) -> np.ndarray:
    """Integration grid from a to b: fixed COAST_STEP_S steps on the clock (so that moving an end
    moves no other point and a fit's finite differences stay smooth), then the end itself."""
    inner = np.arange(np.ceil(a / COAST_STEP_S + 1e-9), np.floor(b / COAST_STEP_S - 1e-9) + 1) * COAST_STEP_S
    return np.concatenate([[a], inner[(inner > a) & (inner < b)], [b]]) if b > a else np.array([a, a + 1e-9])


def _values(profile: VectorProfile, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.ascontiguousarray(t, dtype=float)
    return _memo(getattr(profile, "cache", None), (t.shape, t.tobytes()), lambda: profile.values(t))


def predict(
    problem: Problem,
    stack: Stack,
    profile: VectorProfile,
    t: np.ndarray,
    release_time_s: float,
    physics: Physics | None = None,
    *,
    rate_offset_rad_s: float = 0.0,
    geometry: Geometry | None = None,
) -> dict[str, np.ndarray]:
    """Body poses (POSE_COLUMNS) at times t [s] (t = 0: toss start; t < 0: the stack at rest).

    `profile` gives q4 on the toss clock. `rate_offset_rad_s` is added to q4's rate
    where the vehicles' momenta are taken at separation (the encoder's rate is the
    least certain number of a replay; the diagnosis fits it as a nuisance).
    q6_spring is not modelled here (fastsim is rigid); the caller must not ask for it.
    """
    physics = physics or Physics()
    if physics.q6_spring is not None:
        raise ValueError("fastsim.predict models a rigid q6; use simulate for a q6 spring")
    geom = geometry or Geometry.from_problem(problem)
    t = np.asarray(t, dtype=float)
    q5, q6 = stack.q5_rad, stack.q6_rad
    accel = np.asarray(physics.accel_m_s2, dtype=float)
    drag = physics.drag_per_s
    t_sep = release_time_s + physics.release_delay_s
    out = {c: np.empty_like(t) for c in POSE_COLUMNS}

    # Rest: the stack as it was held before the toss.
    q0 = float(_values(profile, np.array([0.0]))[0][0])
    s0 = shape(geom, M.LINKS, np.array([q0]), q5, q6)
    th0 = stack.theta_rad
    c0 = np.array([stack.x_m, stack.y_m]) + _rot(np.array(th0), s0.com[0])
    rest = t < 0
    out["ab1_x"][rest], out["ab1_y"][rest], out["ab1_theta"][rest] = stack.x_m, stack.y_m, th0
    p4 = c0 + _rot(np.array(th0), s0.rel["L4"][0])
    out["ab2_x"][rest], out["ab2_y"][rest] = p4
    out["ab2_theta"][rest] = th0 + q0 + q5 + q6

    # Toss: theta from the zero angular momentum, along the q4 path.
    grid = _grid(0.0, t_sep)
    qg, qdg = _values(profile, grid)
    sg = shape(geom, M.LINKS, qg, q5, q6)
    dth = cumulative_simpson(-sg.coupling / sg.inertia * qdg, x=grid, initial=0.0)

    def toss_state(tt: np.ndarray) -> tuple:
        q, qd = _values(profile, tt)
        sh = shape(geom, M.LINKS, q, q5, q6)
        th = th0 + np.interp(tt, grid, dth)
        c, cd = translate(c0, np.zeros(2), tt, accel, drag)
        return q, qd, sh, th, c, cd

    toss = (t >= 0) & (t <= t_sep)
    if np.any(toss):
        q, _, sh, th, c, _ = toss_state(t[toss])
        x1 = c + _rot(th, sh.rel["L1"])
        x4 = c + _rot(th, sh.rel["L4"])
        out["ab1_x"][toss], out["ab1_y"][toss], out["ab1_theta"][toss] = x1[:, 0], x1[:, 1], th
        out["ab2_x"][toss], out["ab2_y"][toss] = x4[:, 0], x4[:, 1]
        out["ab2_theta"][toss] = th + q + q5 + q6

    coast = t > t_sep
    if not np.any(coast):
        return out
    sep = _separate(geom, toss_state(np.array([t_sep])), t_sep, q5, q6, rate_offset_rad_s,
                    np.asarray(physics.release_impulse_n_s, dtype=float))
    tc = t[coast]
    # AB2: one rigid body.
    c2, v2, l2 = sep.ab2
    sh2 = shape(geom, M.VEHICLES["AB2"], np.array([sep.q4]), q5, q6)
    w2 = l2 / float(sh2.inertia[0])
    cc, _ = translate(c2, v2, tc - t_sep, accel, drag)
    th4 = sep.theta4 + w2 * (tc - t_sep)
    th1_sep = sep.theta4 - (sep.q4 + q5 + q6)
    x4 = cc + _rot(th4 - sep.theta4, _rot(np.array(th1_sep), sh2.rel["L4"][0])[None, :])
    out["ab2_x"][coast], out["ab2_y"][coast], out["ab2_theta"][coast] = x4[:, 0], x4[:, 1], th4
    x1, thc = coast_ab1(geom, profile, sep, tc, q5, q6, accel, drag)
    out["ab1_x"][coast], out["ab1_y"][coast], out["ab1_theta"][coast] = x1[:, 0], x1[:, 1], thc
    return out


def coast_ab1(geom: Geometry, profile: VectorProfile, sep: Separation, tc: np.ndarray, q5: float, q6: float,
              accel: np.ndarray, drag: float) -> tuple[np.ndarray, np.ndarray]:
    """AB1 (L1 + L2) after separation, q4 replayed, its angular momentum about its CoM constant:
    L1's position (N, 2) and angle (N,) at times tc."""
    c1, v1, l1 = sep.ab1
    tg = _grid(sep.time_s, float(tc[-1]))
    qg, qdg = _values(profile, tg)
    sh1 = shape(geom, M.VEHICLES["AB1"], qg, q5, q6)
    th1 = sep.theta1 + cumulative_simpson((l1 - sh1.coupling * qdg) / sh1.inertia, x=tg, initial=0.0)
    qc, _ = _values(profile, tc)
    shc = shape(geom, M.VEHICLES["AB1"], qc, q5, q6)
    thc = np.interp(tc, tg, th1)
    cc, _ = translate(c1, v1, tc - sep.time_s, accel, drag)
    return cc + _rot(thc, shc.rel["L1"]), thc


def _separate(geom: Geometry, state: tuple, t_sep: float, q5: float, q6: float, rate_offset: float,
              impulse: np.ndarray) -> Separation:
    """Vehicle momenta at separation from the toss state (link velocities), plus the impulse."""
    q, qd, sh, th, c, cd = state
    q, qd, th = float(q[0]), float(qd[0]) + rate_offset, float(th[0])
    thd = -float(sh.coupling[0] / sh.inertia[0]) * qd
    x = {n: c[0] + _rot(np.array(th), sh.rel[n][0]) for n in M.LINKS}
    v = {n: cd[0] + thd * _perp(_rot(np.array(th), sh.rel[n][0])) + _rot(np.array(th), sh.drel[n][0]) * qd
         for n in M.LINKS}
    w = {n: thd + (0.0 if n == "L1" else qd) for n in M.LINKS}
    _, _, joints = geom.links(np.array([q]), q5, q6)
    grasp = c[0] + _rot(np.array(th), joints["J23"][0] - sh.com[0])
    ab1, ab2 = momenta(geom, x, v, w, grasp, impulse)
    return Separation(t_sep, ab1, ab2, th, th + q + q5 + q6, q)


def momenta(geom: Geometry, x: dict, v: dict, w: dict, grasp: np.ndarray,
            impulse: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Each vehicle's (CoM, CoM velocity, angular momentum about its CoM) from its links' states,
    with the release impulse on AB1 at the grasp and the opposite on AB2."""
    out = []
    for vehicle, sign in (("AB1", 1.0), ("AB2", -1.0)):
        names = M.VEHICLES[vehicle]
        m = sum(geom.mass[n] for n in names)
        cv = sum(geom.mass[n] * x[n] for n in names) / m
        vv = sum(geom.mass[n] * v[n] for n in names) / m
        lv = sum(geom.mass[n] * _cross(x[n] - cv, v[n] - vv) + geom.inertia[n] * w[n] for n in names)
        j = sign * impulse
        out.append((cv, vv + j / m, float(lv + _cross(grasp - cv, j))))
    return out
