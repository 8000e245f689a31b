"""CasADi expressions of a planar chain, built by walking its Pinocchio model.

The `pin` wheel ships no `pinocchio.casadi`, so this module reads the model that
`HopModel.chain` built (joint kinds, parents, joint placements, body
inertias, frames) and writes the same kinematics and dynamics as CasADi SX
expressions. Nothing here knows a length or a mass: the model is the geometry.

Coordinates: `q = (x, y, theta, joints...)` (one per velocity; Pinocchio's planar
joint keeps cos/sin instead, see `pinocchio_configuration`), and `v` is Pinocchio's
velocity: the root's (vx, vy, w) in the root frame, then the joint rates. The
dynamics follow Kane's equations with those quasi-velocities:

    M(q) = sum_b J_b^T I_b J_b,    nle(q, v) = sum_b J_b^T I_b Jdot_b v,

which is what Pinocchio's CRBA and nonLinearEffects give (gravity is along z and
does no work in the plane). `TossMaps` specialises that to the toss: with the stack
at zero momentum and only q4 moving, everything is a function of (q4, q4dot).
`kinematics_function` is the same walk for the fast predictor, evaluated numerically on
arrays of samples (`OnArrays`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from hopplan import model as chains
from hopplan.model import HopModel

Pose = tuple[ca.SX, ca.SX, ca.SX]  # (x, y, angle) in the table frame


def _planar(placement: pin.SE3, what: str) -> tuple[float, float, float]:
    """(x, y, angle) of an SE3 that must be a planar motion (rotation about z only)."""
    R, p = placement.rotation, placement.translation
    if abs(R[2, 2] - 1.0) > 1e-12 or abs(p[2]) > 1e-12:
        raise ValueError(f"{what} is not a planar placement (rotation about z, z = 0)")
    return float(p[0]), float(p[1]), float(np.arctan2(R[1, 0], R[0, 0]))


def _compose(a: Pose, b: Pose) -> Pose:
    """Pose b expressed in the frame of pose a, composed into the table frame."""
    c, s = ca.cos(a[2]), ca.sin(a[2])
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2])


@dataclass(frozen=True, eq=False)
class ChainSymbolic:
    """CasADi functions of one chain: kinematics, mass matrix, nle, forward dynamics, momentum.

    Each is a `casadi.Function` of (q) or (q, v) [or (q, v, tau)] as in the module docstring:
      mass_matrix(q) -> (nv, nv);  nle(q, v) -> nv;  aba(q, v, tau) -> nv
      momentum(q, v) -> (p (2) [N s], L_G [N m s] about the CoM);  com(q) -> (2)
      frame(q, v) -> per link frame (x, y, theta, vx, vy, w), rows in `chain.links` order
    """

    chain: chains.Chain
    mass_matrix: ca.Function
    nle: ca.Function
    aba: ca.Function
    momentum: ca.Function
    com: ca.Function
    com_velocity: ca.Function
    frame: ca.Function
    masses: tuple[ca.SX, ...] = ()  # with `build`'s masses: each function's last input, the links' masses

    @property
    def nv(self) -> int:
        """Number of velocities: 3 of the root, then one per free joint."""
        return self.chain.model.nv


def pinocchio_configuration(q: np.ndarray) -> np.ndarray:
    """Pinocchio's configuration (x, y, cos, sin, joints...) from `q = (x, y, theta, joints...)`."""
    return chains.configuration(q[0], q[1], q[2], q[3:])


def _joint_poses(model: pin.Model, q: ca.SX) -> list[Pose]:
    """Walk a Pinocchio model (a planar root, then revolute-z joints): each joint frame's pose in
    the table frame as expressions of q = (x, y, theta, joints...); index 0 is the universe."""
    poses: list[Pose] = [(ca.SX(0), ca.SX(0), ca.SX(0))]
    for i in range(1, model.njoints):
        joint = model.joints[i]
        kind, iv = joint.shortname(), joint.idx_v
        placement = _planar(model.jointPlacements[i], f"joint {model.names[i]}")
        placed = _compose(poses[model.parents[i]], placement)
        if kind == "JointModelPlanar":
            motion = (q[iv], q[iv + 1], q[iv + 2])
        elif kind == "JointModelRZ":
            motion = (ca.SX(0), ca.SX(0), q[iv])
        else:
            raise ValueError(f"joint {model.names[i]}: {kind} is not a planar chain joint")
        poses.append(_compose(placed, motion))
    return poses


def _link_pose(ch: chains.Chain, poses: list[Pose], name: str) -> Pose:
    """The pose of link `name`'s CoM frame from the joint poses."""
    fr = ch.model.frames[ch.frame_ids[name]]
    return _compose(poses[fr.parentJoint], _planar(fr.placement, f"frame {name}"))


def build(ch: chains.Chain, masses: ca.SX | None = None) -> ChainSymbolic:
    """Walk `ch.model` (a planar root, then revolute-z joints) and build its CasADi functions. With
    `masses` (a symbol, one per link of a chain whose joints are all free), the links' masses are
    that input of each function, not the model's numbers: one function for every mass a fit tries."""
    model = ch.model
    if masses is not None and (ch.locked or masses.numel() != len(ch.links)):
        raise ValueError(f"chain {'+'.join(ch.links)}: masses as inputs need every joint free, one mass per link")
    extra = () if masses is None else (masses,)
    nv = model.nv
    q, v = ca.SX.sym("q", nv), ca.SX.sym("v", nv)
    th = q[2]
    # qdot in coordinates from Pinocchio's velocity: the root velocity is in the root frame.
    c, s = ca.cos(th), ca.sin(th)
    qdot = ca.vertcat(c * v[0] - s * v[1], s * v[0] + c * v[1], v[2:])
    poses = _joint_poses(model, q)

    mass = ca.SX(0)
    Mq = ca.SX.zeros(nv, nv)
    nle = ca.SX.zeros(nv)
    first_moment = ca.SX.zeros(2)
    bodies = []  # (mass, Izz, CoM position (2), angle) per body
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        if inertia.mass == 0.0:
            continue
        m = inertia.mass if masses is None else masses[i - 1]  # joint i carries link i-1 alone
        lever = inertia.lever
        x, y, angle = _compose(poses[i], (ca.SX(lever[0]), ca.SX(lever[1]), ca.SX(0)))
        r = ca.vertcat(x, y)
        izz = float(inertia.inertia[2, 2])
        J_r = ca.mtimes(ca.jacobian(r, q), ca.jacobian(qdot, v))  # d(rdot)/dv
        J_a = ca.mtimes(ca.jacobian(angle, q), ca.jacobian(qdot, v))
        rdot, adot = ca.mtimes(J_r, v), ca.mtimes(J_a, v)
        bias_r = ca.mtimes(ca.jacobian(rdot, q), qdot)  # Jdot v
        bias_a = ca.mtimes(ca.jacobian(adot, q), qdot)
        Mq += m * ca.mtimes(J_r.T, J_r) + izz * ca.mtimes(J_a.T, J_a)
        nle += m * ca.mtimes(J_r.T, bias_r) + izz * ca.mtimes(J_a.T, bias_a)
        mass += m
        first_moment += m * r
        bodies.append((m, izz, r, rdot, adot))

    com = first_moment / mass
    p = sum((m * rd for m, _, _, rd, _ in bodies), ca.SX.zeros(2))
    L_G = sum((m * ((r[0] - com[0]) * rd[1] - (r[1] - com[1]) * rd[0]) + izz * ad
               for m, izz, r, rd, ad in bodies), ca.SX(0))

    rows = []
    for name in ch.links:
        pos = ca.vertcat(*_link_pose(ch, poses, name))
        rows.append(ca.vertcat(pos, ca.mtimes(ca.jacobian(pos, q), qdot)).T)

    tau = ca.SX.sym("tau", nv)
    return ChainSymbolic(
        chain=ch,
        mass_matrix=ca.Function("mass_matrix", [q, *extra], [Mq]),
        nle=ca.Function("nle", [q, v, *extra], [nle]),
        aba=ca.Function("aba", [q, v, tau, *extra], [ca.solve(Mq, tau - nle)]),
        momentum=ca.Function("momentum", [q, v, *extra], [p, L_G]),
        com=ca.Function("com", [q, *extra], [com]),
        com_velocity=ca.Function("com_velocity", [q, v, *extra], [p / mass]),
        frame=ca.Function("frame", [q, v, *extra], [ca.vertcat(*rows)]),
        masses=extra,
    )


@dataclass(frozen=True, eq=False)
class TossMaps:
    """The toss at zero momentum as functions of q4 alone (docs/physics.md), as CasADi SX functions.

      root_rate(q4, q4dot) -> root velocity (vx, vy, w) of L1 in its own frame [m/s, rad/s]
      forward(q4, q4dot, tau) -> q4ddot [rad/s^2]      (servo torque tau [N m] on q4)
      inverse(q4, q4dot, q4ddot) -> tau [N m]          (the torque that motion takes)
      launch(q4, q4dot, theta1) -> (v_ab1 (2) [m/s], spin_ab1 [rad/s], v_ab2 (2), spin_ab2)
          each vehicle right after a release at this state, table frame (`model.handoff` on
          the toss's link states); theta1 is AB1 body's angle then.
    """

    toss: ChainSymbolic
    ab1: ChainSymbolic
    root_rate: ca.Function
    forward: ca.Function
    inverse: ca.Function
    launch: ca.Function


def root_velocity(chain: ChainSymbolic, q: ca.SX, rates: ca.SX, spin_momentum: ca.SX | float = 0.0) -> ca.SX:
    """The root velocity (Pinocchio's, in the root frame) at which the chain at `q` with joint
    `rates` has zero linear momentum and angular momentum `spin_momentum` about its CoM.

    The momentum is linear in the root velocity vb (h = A vb + b), so vb = -A^-1 b."""
    vb = ca.SX.sym("vb", 3)
    p, L = chain.momentum(q, ca.vertcat(vb, rates), *chain.masses)
    h = ca.vertcat(p, L - spin_momentum)
    return -ca.solve(ca.jacobian(h, vb), ca.substitute(h, vb, ca.SX.zeros(3)))


def kinematics_function(model: HopModel, links: Sequence[str]) -> OnArrays:
    """The link CoMs of the chain of `links` (all its joints free), its root link at the origin at
    angle zero, as one CasADi Function of its joints q (nj) generated by walking its Pinocchio
    model, evaluated on arrays (`OnArrays`): the fast predictor's kinematics.

    Output per sample: each link's CoM (x, y) [m]; then for each of the chain's joints among
    q4, q6 (`SHAPE_JOINTS`), each link's d(x, y, angle)/dq. A function of the geometry alone, so
    it is kept on the model and shared with the models `with_mass` makes from it."""
    def make() -> OnArrays:
        ch = model.chain(links, free=chains.inner_joints(links))
        qj = ca.SX.sym("q", ch.nj)
        poses = _joint_poses(ch.model, ca.vertcat(0, 0, 0, qj))
        links_at = [ca.vertcat(*_link_pose(ch, poses, name)) for name in ch.links]
        out = [p[:2] for p in links_at]
        for j in (j for j in ch.joints if j in SHAPE_JOINTS):
            out += [ca.jacobian(p, qj[ch.joints.index(j)]) for p in links_at]
        return OnArrays(ca.Function("kinematics", [qj], [ca.densify(ca.cse(ca.vertcat(*out)))]))

    return model.cached(("symbolic.kinematics", tuple(links)), make, geometry=True)


SHAPE_JOINTS = ("q4", "q6")  # the joints that move in a toss or a coast (q5, the grasp, is held)


class OnArrays:
    """A CasADi Function of one column (n) with one dense column output (m), evaluated at N points
    at once: x (n, N) -> (m, N). Through `map` of a few fixed sizes (making a map costs more
    than evaluating it) and buffers on numpy memory (converting a large DM to numpy costs more
    than the evaluation)."""

    SIZES = (1, 8, 64, 512)

    def __init__(self, f: ca.Function) -> None:
        self.function = f
        self.n_in, self.n_out = f.size1_in(0), f.size1_out(0)
        self._maps: dict[int, tuple] = {}

    def _map(self, size: int) -> tuple:
        if size not in self._maps:
            buf, run = self.function.map(size).buffer()
            arg, res = np.zeros(size * self.n_in), np.empty(size * self.n_out)
            buf.set_arg(0, memoryview(arg))
            buf.set_res(0, memoryview(res))
            self._maps[size] = (buf, run, arg, res)  # buf holds the memory views run() uses
        return self._maps[size]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        n = x.shape[1]
        out = np.empty((n, self.n_out))
        start = 0
        while start < n:
            k = min(n - start, self.SIZES[-1])
            size = next(s for s in self.SIZES if s >= k)
            _, run, arg, res = self._map(size)
            arg[: k * self.n_in] = x[:, start:start + k].T.ravel()  # column-major (n, k)
            arg[k * self.n_in:] = 0.0
            run()
            out[start:start + k] = res[: k * self.n_out].reshape(k, self.n_out)
            start += k
        return np.ascontiguousarray(out.T)  # rows contiguous: what the callers slice


def symbolic(model: HopModel, links: Sequence[str] = chains.LINKS, free: Sequence[str] = ("q4",),
             locked_at: dict[str, float] | None = None) -> ChainSymbolic:
    """`build` of `model.chain(links, free, locked_at)`, built once and kept on the model."""
    ch = model.chain(links, free, locked_at)
    return model.cached(("symbolic", ch), lambda: build(ch))


def toss_maps(model: HopModel) -> TossMaps:
    """Build the zero-momentum toss functions (`model.toss_maps` builds them once and keeps them)."""
    toss = symbolic(model, chains.LINKS, ("q4",))
    ab1 = symbolic(model, chains.VEHICLES["AB1"], ("q4",))
    q4, q4d, q4dd, tau, th1 = (ca.SX.sym(n) for n in ("q4", "q4dot", "q4ddot", "tau", "theta1"))

    qz = ca.vertcat(0, 0, 0, q4)  # translation and rotation do not change the local dynamics
    v_root = root_velocity(toss, qz, q4d)
    v = ca.vertcat(v_root, q4d)

    Mq, nle = toss.mass_matrix(qz), toss.nle(qz, v)
    a = ca.solve(Mq, ca.vertcat(0, 0, 0, tau) - nle)
    # Inverse: base rows give the root acceleration, the q4 row the torque.
    ab = ca.solve(Mq[:3, :3], -(Mq[:3, 3] * q4dd + nle[:3]))
    tau_needed = ca.mtimes(Mq[3, :3], ab) + Mq[3, 3] * q4dd + nle[3]

    frames = toss.frame(ca.vertcat(0, 0, th1, q4), v)
    links = {n: frames[k, :] for k, n in enumerate(toss.chain.links)}
    momenta = chains.handoff(model, links)  # no impulse: the nominal release
    v_ab1, v_ab2 = (ca.vertcat(*momenta[vh].velocity) for vh in ("AB1", "AB2"))
    spin_ab2 = links[chains.BODY_LINK["AB2"]][5]
    return TossMaps(
        toss=toss,
        ab1=ab1,
        root_rate=ca.Function("root_rate", [q4, q4d], [v_root]),
        forward=ca.Function("forward", [q4, q4d, tau], [a[3]]),
        inverse=ca.Function("inverse", [q4, q4d, q4dd], [tau_needed]),
        launch=ca.Function("launch", [q4, q4d, th1], [v_ab1, v_root[2], v_ab2, spin_ab2]),
    )
