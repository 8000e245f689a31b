"""Forward simulation of the hop: toss, release, coast, with momentum as part of the state.

Each phase integrates one free-floating chain (model.Chain) in centroidal form:

    y = (c_x, c_y, cdot_x, cdot_y, L_G, theta, q_f..., qdot_f...)

c is the chain's CoM, L_G its angular momentum about c, theta the root link's
angle, q_f the joints moved by dynamics (servo torque, the grasp q5 and q6 springs). A joint
moved by a profile (the ideal servo, a replayed recording) is read from it. The
root velocity follows from the momentum, A_b v_b = h - A_j qdot_j (A: Pinocchio's
centroidal map), so momentum is what the external forces make it, exactly
(constant without them), and the free joints' accelerations come from the
joint-space dynamics M a + nle = tau solved for the unknown accelerations.

Release hands each vehicle the momentum its links have at that instant, computed
from the stack's state (no finite differences), by `model.handoff` (the one hand-off,
shared with the fast predictor, which this simulator checks in the tests).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from hopplan import integrate
from hopplan import model as hm
from hopplan.commands import JointCommand
from hopplan.errors import HopplanError
from hopplan.model import HopModel
from hopplan.problem import check_release_time, check_run_length
from hopplan.results import Hop, Launch, Release, link_momenta, momentum_error
from hopplan.scenario import NOMINAL, Physics, Profile, Stack, translate
from hopplan.servo import ServoModel, make_servo

RTOL = 1e-9
ATOL = 1e-11
_PLANAR_ROWS = (0, 1, 5)  # x, y momentum and z angular momentum rows of the centroidal map


def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve a 3x3 system by its adjugate (np.linalg.solve's overhead dominates at this size)."""
    (a, b_, c), (d, e, f), (g, h, i) = A.tolist()
    co = (e * i - f * h, f * g - d * i, d * h - e * g)
    det = a * co[0] + b_ * co[1] + c * co[2]
    inv = np.array([[co[0], c * h - b_ * i, b_ * f - c * e],
                    [co[1], a * i - c * g, c * d - a * f],
                    [co[2], b_ * g - a * h, a * e - b_ * d]]) / det
    return inv @ b


class SimulationError(HopplanError, RuntimeError):
    """The run did not happen as asked (e.g. the joint never reached the release angle)."""


@dataclass(eq=False)
class _Phase:
    """One chain's dynamics in centroidal form, with what drives each of its free joints."""

    chain: hm.Chain
    command: JointCommand
    servo: ServoModel
    profile: Profile | None  # prescribes q4 when given (or when the servo is ideal)
    physics: Physics
    released: bool
    q0: dict[str, float]  # spring rest angles
    masses: dict[str, float]  # link -> mass [kg] (for the drag on each vehicle)
    data: pin.Data = field(init=False)
    integrated: tuple[str, ...] = field(init=False)  # joints carried in y, in chain order
    body: str = field(init=False)  # for what acts on the CoM: "stack" (the toss), "AB1" or "AB2"

    def __post_init__(self) -> None:
        ch = self.chain
        self.data = ch.data()
        self.body = next((v for v, links in hm.VEHICLES.items() if links == ch.links), "stack")
        if self.profile is None and self.servo.prescribes and "q4" in ch.joints:
            self.profile = self.command
        self.integrated = tuple(j for j in ch.joints if not (j == "q4" and self.profile is not None))
        self._known = np.array([ch.joint_index(j) for j in ch.joints if j not in self.integrated], int)
        self._unknown = np.array([0, 1, 2] + [ch.joint_index(j) for j in self.integrated], int)
        self._slots = [(ch.joint_index(j) - 3, self.integrated.index(j) if j in self.integrated else -1)
                       for j in ch.joints]

    @property
    def n(self) -> int:
        """Number of joints integrated in the state y."""
        return len(self.integrated)

    @property
    def rigid(self) -> bool:
        """No joint moves: the chain is one rigid body and its motion has a closed form."""
        return self.chain.nj == 0

    def joints(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Angles, rates and (for prescribed joints) accelerations of the chain's free joints."""
        nj = self.chain.nj
        q, qd, qdd = np.zeros(nj), np.zeros(nj), np.zeros(nj)
        for k, i in self._slots:
            if i < 0:
                q[k], qd[k], qdd[k] = self.profile.at(t)
            else:
                q[k], qd[k] = y[6 + i], y[6 + self.n + i]
        return q, qd, qdd

    def velocity(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pinocchio (q, v) from the state: the root velocity follows from the momentum."""
        ch = self.chain
        qj, qdj, qddj = self.joints(t, y)
        q = hm.configuration(0.0, 0.0, y[5], qj)
        A = pin.computeCentroidalMap(ch.model, self.data, q).take(_PLANAR_ROWS, axis=0)
        h = np.array([ch.mass_kg * y[2], ch.mass_kg * y[3], y[4]])
        vb = _solve3(A[:, :3], h - A[:, 3:] @ qdj)
        com = self.data.com[0]
        q[0] = y[0] - com[0]  # root position from the CoM
        q[1] = y[1] - com[1]
        return q, np.concatenate([vb, qdj]), qddj

    def dynamics(self, t: float, q: np.ndarray, v: np.ndarray, qddj: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations a and torques tau (nv): M a + nle = tau, unknown a where tau is known."""
        ch = self.chain
        tau = np.zeros(ch.model.nv)
        for j in self.integrated:
            i = ch.joint_index(j)
            tau[i] = self.torque(t, j, q[i + 1], v[i])
        if not self._known.size:
            return pin.aba(ch.model, self.data, q, v, tau).copy(), tau
        M = pin.crba(ch.model, self.data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(ch.model, self.data, q, v)
        K, U = self._known, self._unknown
        a = np.zeros(ch.model.nv)
        a[K] = qddj[K - 3]
        a[U] = np.linalg.solve(M[np.ix_(U, U)], tau[U] - nle[U] - M[np.ix_(U, K)] @ a[K])
        tau[K] = M[K] @ a + nle[K]
        return a, tau

    def torque(self, t: float, name: str, q: float, qd: float) -> float:
        """Torque [N m] on a free joint: the servo on q4, a passive joint's spring-damper."""
        if name == "q4":
            return self.servo.torque(t, q, qd, self.command, self.released)
        k, c = self.physics.spring(name)
        return -k * (q - self.q0[name]) - c * qd

    def state(self, t: float, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Pinocchio (q, v), joint accelerations a (nv) and joint torques tau (nv) at (t, y)."""
        q, v, qddj = self.velocity(t, y)
        if self.rigid:
            return q, v, np.zeros(3), np.zeros(3)
        a, tau = self.dynamics(t, q, v, qddj)
        return q, v, a, tau

    def rhs(self, t: float, y: np.ndarray) -> np.ndarray:
        """dy/dt of the phase state (see the module docstring)."""
        q, v, qddj = self.velocity(t, y)
        dy = np.empty_like(y)
        dy[0:2] = y[2:4]
        dy[2:4] = self.physics.ambient(y[2:4], self.body)
        dy[4] = self.couple(q, v)
        dy[5] = v[2]
        if self.n:
            a, _ = self.dynamics(t, q, v, qddj)
            for i, j in enumerate(self.integrated):
                k = self.chain.joint_index(j)
                dy[6 + i] = v[k]
                dy[6 + self.n + i] = a[k]
        return dy


    def couple(self, q: np.ndarray, v: np.ndarray) -> float:
        """Torque [N m] about the stack's CoM in the toss from the drag on each vehicle's CoM: the
        vehicles move apart, so their drags (whose sum `ambient` has) also turn the stack. Zero
        for a vehicle's own chain (its drag acts at its CoM) and without drag."""
        drag = self.physics.drag(self.body)
        if self.body != "stack" or not np.any(drag):
            return 0.0
        ch, data = self.chain, self.data
        pin.forwardKinematics(ch.model, data, q, v)
        pin.updateFramePlacements(ch.model, data)
        at, force = [], []
        for links in hm.VEHICLES.values():
            m = sum(self.masses[n] for n in links)
            at.append(sum(self.masses[n] * data.oMf[ch.frame_ids[n]].translation[:2] for n in links) / m)
            force.append(-drag * sum(self.masses[n] * hm.frame_velocity(ch, data, n)[:2] for n in links))
        com = sum(self.masses[n] * data.oMf[ch.frame_ids[n]].translation[:2] for n in ch.links) / ch.mass_kg
        return float(sum((x[0] - com[0]) * f[1] - (x[1] - com[1]) * f[0] for x, f in zip(at, force)))

    def initial(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Phase state y from a Pinocchio (q, v) of this chain."""
        h = pin.computeCentroidalMomentum(self.chain.model, self.data, q, v)
        joints = {j: (q[self.chain.joint_index(j) + 1], v[self.chain.joint_index(j)]) for j in self.chain.joints}
        momentum = hm.VehicleMomentum(self.data.com[0][:2], h.linear[:2] / self.chain.mass_kg, h.angular[2])
        return self.start(momentum, hm.root_pose(q)[2], joints)

    def start(self, momentum: hm.VehicleMomentum, theta: float, joints: dict[str, tuple[float, float]]) -> np.ndarray:
        """Phase state y from the chain's momentum, its root angle and its joints' (angle, rate)."""
        y = np.zeros(6 + 2 * self.n)
        y[0:2], y[2:4], y[4], y[5] = momentum.com, momentum.velocity, momentum.spin_momentum, theta
        for i, j in enumerate(self.integrated):
            y[6 + i], y[6 + self.n + i] = joints[j]
        return y

    def rest_time(self) -> float | None:
        """When a prescribed joint stops for good (end of its profile), if it does."""
        if self.profile is None:
            return None
        return getattr(self.profile, "end_time_s", None)

    def settle_event(self) -> Callable[[float, np.ndarray], float] | None:
        """Event: the servo-driven joint came to rest for good (after release); it crosses zero downward."""
        if not self.released or "q4" not in self.integrated or self.n != 1:
            return None

        def settled(t: float, y: np.ndarray) -> float:
            return self.servo.settle(t, y[6], y[7], self.command)

        return settled

    def locked(self, model: HopModel, t: float, y: np.ndarray) -> tuple[_Phase, np.ndarray]:
        """The same chain with its joints locked where they are now (one rigid body), and its state."""
        qj = self.joints(t, y)[0]
        locked = {**self.chain.locked, **dict(zip(self.chain.joints, qj))}
        ch = model.chain(self.chain.links, (), locked)
        rigid = _Phase(ch, self.command, self.servo, None, self.physics, self.released, self.q0, self.masses)
        return rigid, y[:6].copy()


@dataclass(eq=False)
class _Segment:
    """One phase over [t0, t1]: a dense ODE solution, or a rigid chain's closed form."""

    phase: _Phase
    t0: float
    t1: float
    y0: np.ndarray
    sol: integrate.Solution | None = None  # None for a rigid chain

    def sample(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Link states (N, 6) = (x, y, theta, vx, vy, w) per link, and "q4" (N, 3): angle, rate, torque."""
        if self.sol is not None:
            rows = [_sample(self.phase, tk, self.sol(tk)) for tk in t]
            return {k: np.array([r[k] for r in rows]) for k in rows[0]}
        ph, ch = self.phase, self.phase.chain
        spin = ph.velocity(self.t0, self.y0)[1][2]
        base = _sample(ph, self.t0, self.y0)
        c, vc = translate(self.y0[0:2], self.y0[2:4], t - self.t0, ph.physics, ph.body)
        theta = self.y0[5] + spin * (t - self.t0)
        out = {}
        for name in ch.links:
            x, yy, th = base[name][:3]
            d0 = np.array([x, yy]) - self.y0[0:2]  # from the CoM at t0, turning with the body
            turn = theta - self.y0[5]
            cs, sn = np.cos(turn), np.sin(turn)
            dx, dy = cs * d0[0] - sn * d0[1], sn * d0[0] + cs * d0[1]
            out[name] = np.column_stack([c[:, 0] + dx, c[:, 1] + dy, th + turn,
                                         vc[:, 0] - spin * dy, vc[:, 1] + spin * dx, np.full_like(t, spin)])
        if "q4" in ch.locked:
            out["q4"] = np.column_stack([np.full_like(t, ch.locked["q4"]), np.zeros_like(t), np.zeros_like(t)])
        return out


def _integrate(phase: _Phase, y0: np.ndarray, t0: float, t1: float,
               event: Callable[[float, np.ndarray], float] | None = None, direction: int = 0,
               rtol: float = RTOL) -> integrate.Solution | None:
    """Dense solution of a phase from t0 to t1 (or to the event's root); None if t1 <= t0."""
    if t1 <= t0:
        return None
    try:
        return integrate.solve(phase.rhs, t0, t1, y0, rtol=rtol, atol=rtol * ATOL / RTOL, event=event,
                               direction=direction)
    except integrate.IntegrationError as exc:
        raise SimulationError(f"integration failed: {exc}") from None


def _coast(model: HopModel, phase: _Phase, y0: np.ndarray, t0: float, t1: float) -> list[_Segment]:
    """A vehicle's coast: integrate while its joint moves, then the closed form of a rigid body."""
    if phase.rigid:
        return [_Segment(phase, t0, t1, y0)]
    t_rest = phase.rest_time()
    event = phase.settle_event()
    end = min(t1, t_rest) if t_rest is not None else t1
    sol = _integrate(phase, y0, t0, end, event, direction=-1)
    if sol is None:
        t_stop, y_stop, segments = t0, y0, []
    else:
        stopped = sol.event_time is not None
        t_stop = sol.event_time if stopped else end
        segments = [_Segment(phase, t0, t_stop, y0, sol)]
        if t_stop >= t1:
            return segments
        y_stop = sol(t_stop)
        if not stopped and t_rest is None:
            return segments
    rigid, y_rigid = phase.locked(model, t_stop, y_stop)
    return [*segments, _Segment(rigid, t_stop, t1, y_rigid)]


@dataclass(eq=False)
class _Separated:
    """The toss up to separation, and each vehicle's coast phase and start state."""

    toss: list[_Segment]
    release: Release
    ab1: _Phase
    ab2: _Phase
    y1: np.ndarray
    y2: np.ndarray

    @property
    def t_sep(self) -> float:
        """When the grippers part [s]."""
        return self.release.separation_time_s


def _toss(
    model: HopModel,
    command: JointCommand,
    servo: ServoModel,
    profile: Profile | None,
    stack: Stack,
    physics: Physics,
    release_time_s: float | None,
    max_time_s: float,
    rtol: float = RTOL,
) -> _Separated:
    """Toss from rest until release, then hand each vehicle its links' momentum (`_handoff`); the
    stack's rest before it (`Stack.rest_s`, toss-clock times from -rest_s) is a rigid segment;
    `physics` is what the run adds to the problem file's [physics]."""
    physics = Physics.of(model.problem).plus(physics)
    locks = {"q5": stack.q5_rad, "q6": stack.q6_rad}
    springy = tuple(j for j in locks if physics.spring(j) is not None)  # passive joints that move

    def phase(links: tuple[str, ...], free: tuple[str, ...], released: bool) -> _Phase:
        return _Phase(model.chain(links, free, locks), command, servo,
                      profile if "q4" in free else None, physics, released, locks, model.mass)

    toss = phase(hm.LINKS, ("q4", *springy), False)
    qj = [stack.q4_rad] + [locks[j] for j in springy]
    y_rest = toss.initial(hm.configuration(stack.x_m, stack.y_m, stack.theta_rad, qj),
                          np.zeros(toss.chain.model.nv))
    rest: list[_Segment] = []
    y0 = y_rest.copy()
    if stack.rest_s > 0:  # still where its rest began, then carried by the field as one rigid body
        dx, dv = stack.drift(physics, np.array([stack.rest_s]))
        y0[0:2] += dx[0]
        y0[2:4] = dv[0]
        rigid, y_rigid = toss.locked(model, 0.0, y_rest)
        rest = [_Segment(rigid, -stack.rest_s, 0.0, y_rigid)]

    segments, t_rel, y_rel = _until_release(toss, y0, command, servo.name, release_time_s, max_time_s, rtol)
    segments = rest + segments
    q4_rel, q4d_rel = (float(x[0]) for x in toss.joints(t_rel, y_rel)[:2])
    # The grippers part [gripper] latency_s after the open command (and may part a little later still).
    delay = model.problem.gripper.latency_s + physics.release_delay_s
    t_sep, y_sep = t_rel + delay, y_rel
    if delay > 0:
        sol = _integrate(toss, y_rel, t_rel, t_sep, rtol=rtol)
        y_sep = sol(t_sep)
        segments.append(_Segment(toss, t_rel, t_sep, y_rel, sol))

    q6_free = ("q6",) if "q6" in springy else ()
    ab1 = phase(hm.VEHICLES["AB1"], ("q4",), True)
    ab2 = phase(hm.VEHICLES["AB2"], q6_free, True)
    y1, y2, links = _handoff(model, toss, ab1, ab2, t_sep, y_sep)
    spin1 = ab1.velocity(t_sep, y1)[1][2]
    v2v = ab2.velocity(t_sep, y2)[1]
    spin2 = v2v[2] + (v2v[3] if q6_free else 0.0)  # AB2's body L4 turns with L3 plus q6
    release = Release(t_rel, q4_rel, q4d_rel, Launch(tuple(y1[2:4]), spin1), Launch(tuple(y2[2:4]), spin2),
                      tuple(links["L1"][:3]), tuple(links["L4"][:3]), t_sep, tuple(y1[0:2]))
    return _Separated(segments, release, ab1, ab2, y1, y2)


def _until_release(toss: _Phase, y0: np.ndarray, command: JointCommand, servo: str, release_time_s: float | None,
                   max_time_s: float, rtol: float) -> tuple[list[_Segment], float, np.ndarray]:
    """The toss from rest until q4 reaches the release angle (or until the given release time):
    its segment, the release instant and the state then."""
    if release_time_s is None:
        target, sign = command.release_rad, command.direction

        def reach(t: float, y: np.ndarray) -> float:
            return sign * (toss.joints(t, y)[0][0] - target)

        sol = _integrate(toss, y0, 0.0, max_time_s, reach, rtol=rtol)
        if sol.event_time is None:
            raise SimulationError(
                f"q4 never reached the release angle {math.degrees(target):.4g} deg within "
                f"{max_time_s:g} s with the {servo} servo"
            )
        t_rel = sol.event_time
    else:
        sol = _integrate(toss, y0, 0.0, release_time_s, rtol=rtol)
        t_rel = release_time_s
    return [_Segment(toss, 0.0, t_rel, y0, sol)], t_rel, (sol(t_rel) if sol is not None else y0)


def _handoff(model: HopModel, toss: _Phase, ab1: _Phase, ab2: _Phase, t: float,
             y: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """Each vehicle's coast state at separation (`model.handoff`: its links' momentum plus the
    release impulse), and the links' states (x, y, theta, vx, vy, w) then."""
    links = _sample(toss, t, y)
    q, v, _ = toss.velocity(t, y)
    joints = {j: (q[toss.chain.joint_index(j) + 1], v[toss.chain.joint_index(j)]) for j in toss.chain.joints}
    grasp = hm.point(toss.chain, toss.data, "L2", model.anchors["L2"][1])  # the frames are placed by _sample
    momenta = hm.handoff(model, links, toss.physics.release_impulse_n_s, grasp)
    return (ab1.start(momenta["AB1"], links["L1"][2], joints),
            ab2.start(momenta["AB2"], links["L3"][2], joints), links)


def launch(
    model: HopModel,
    command: JointCommand,
    *,
    servo: ServoModel | None = None,
    profile: Profile | None = None,
    stack: Stack | None = None,
    physics: Physics = NOMINAL,
    release_time_s: float | None = None,
    max_time_s: float | None = None,
    rtol: float = RTOL,
) -> Release:
    """Only the toss and the release: what each vehicle leaves with (no coast, no columns).

    `rtol` is the integrator's relative tolerance; the momentum hand-off is exact at any.
    """
    servo = servo or make_servo(model.problem)
    stack = stack or Stack.nominal(model, command.start_rad)
    max_time_s = max_time_s or model.problem.defaults.simulate.duration_s
    return _toss(model, command, servo, profile, stack, physics, release_time_s, max_time_s, rtol).release


def simulate(
    model: HopModel,
    command: JointCommand,
    *,
    servo: ServoModel | None = None,
    profile: Profile | None = None,
    stack: Stack | None = None,
    physics: Physics = NOMINAL,
    release_time_s: float | None = None,
    duration_s: float | None = None,
    output_rate_hz: float | None = None,
    times: np.ndarray | None = None,
) -> Hop:
    """Fly `command` through the servo (or replay `profile` for q4) and coast to `duration_s`.

    Release (the gripper's open command) is when q4 reaches the command's release angle, or at
    `release_time_s`; `[gripper] latency_s` plus `physics.release_delay_s` later the vehicles
    separate. `physics` is what the run adds to the problem file's [physics] (`Physics.plus`). The
    columns are sampled at `output_rate_hz` from 0 to `duration_s`, or at the given `times` [s]
    (t = 0: toss start; from -`stack.rest_s`, the stack's rest).
    """
    d = model.problem.defaults.simulate
    if times is not None:
        t = np.asarray(times, dtype=float)
        duration_s = float(t[-1])
    else:
        duration_s = d.duration_s if duration_s is None else duration_s
        rate = output_rate_hz or d.output_rate_hz
        check_run_length(duration_s, rate, "duration")
        t = np.arange(0.0, duration_s + 0.5 / rate, 1.0 / rate)
    check_release_time(release_time_s, duration_s)
    servo = servo or make_servo(model.problem)
    stack = stack or Stack.nominal(model, command.start_rad)
    sep = _toss(model, command, servo, profile, stack, physics, release_time_s, duration_s)
    coast = (_coast(model, sep.ab1, sep.y1, sep.t_sep, duration_s),
             _coast(model, sep.ab2, sep.y2, sep.t_sep, duration_s))
    cols = _columns(model, t, sep, coast, command)
    return Hop(
        columns=cols,
        release=sep.release,
        momentum_error=momentum_error(model, cols),
        com_drift_m=float(np.max(np.hypot(cols["com_x"] - cols["com_x"][0], cols["com_y"] - cols["com_y"][0]))),
        servo="replay" if profile is not None else servo.name,
    )


def _sample(phase: _Phase, t: float, y: np.ndarray) -> dict:
    """Each link's (x, y, theta, vx, vy, w) in the table frame, and q4's angle, rate and torque."""
    ch = phase.chain
    q, v, _, tau = phase.state(t, y)
    pin.forwardKinematics(ch.model, phase.data, q, v)
    pin.updateFramePlacements(ch.model, phase.data)
    angles = hm.link_angles(ch, y[5], q[4:])
    out: dict = {}
    for name in ch.links:
        x, yy = phase.data.oMf[ch.frame_ids[name]].translation[:2]
        out[name] = (x, yy, angles[name], *hm.frame_velocity(ch, phase.data, name))
    if "q4" in ch.joints:
        i = ch.joint_index("q4")
        out["q4"] = (q[i + 1], v[i], tau[i])
    return out


def _sample_segments(segments: list[_Segment], t: np.ndarray) -> dict[str, np.ndarray]:
    """Sample consecutive segments at sorted times t (each time to the segment that holds it)."""
    parts: list[dict[str, np.ndarray]] = []
    bounds = np.searchsorted(t, [s.t1 for s in segments[:-1]], side="right")
    for seg, idx in zip(segments, np.split(np.arange(t.size), bounds)):
        if idx.size:
            parts.append(seg.sample(t[idx]))
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _columns(model: HopModel, t: np.ndarray, sep: _Separated, coast: tuple[list[_Segment], ...],
             command: JointCommand) -> dict[str, np.ndarray]:
    """Recording-style columns at times t: the stack before separation, the two vehicles after."""
    before = t[t < sep.t_sep] if sep.t_sep > 0 else t[:0]
    after = t[t >= sep.t_sep]
    blocks = []
    if before.size:
        blocks.append(_sample_segments(sep.toss, before))
    if after.size:
        blocks.append({**_sample_segments(coast[0], after), **_sample_segments(coast[1], after)})
    s = {k: np.concatenate([b[k] for b in blocks]) for k in blocks[0]}
    link, q4 = {n: s[n] for n in hm.LINKS}, s["q4"]
    cmd = np.array([command.at(tk) for tk in t]).reshape(-1, 3)
    mass = model.mass
    cols = {
        "t": t,
        "ab1_x": link["L1"][:, 0], "ab1_y": link["L1"][:, 1], "ab1_theta": link["L1"][:, 2],
        "ab2_x": link["L4"][:, 0], "ab2_y": link["L4"][:, 1], "ab2_theta": link["L4"][:, 2],
        "q4": q4[:, 0], "q4_cmd": cmd[:, 0],
        "q4dot": q4[:, 1], "q4dot_cmd": cmd[:, 1], "tau4": q4[:, 2],
        "q5": link["L3"][:, 2] - link["L2"][:, 2], "q6": link["L4"][:, 2] - link["L3"][:, 2],
        "gripper_open": (t >= sep.release.time_s).astype(float),
    }
    for n in hm.LINKS:
        for k, key in enumerate(("x", "y", "theta", "vx", "vy", "omega")):
            cols[f"{n.lower()}_{key}"] = link[n][:, k]
    for vehicle, names in hm.VEHICLES.items():
        m = model.vehicle_mass(vehicle)
        for k, key in ((0, "com_x"), (1, "com_y"), (3, "vx"), (4, "vy")):
            cols[f"{vehicle.lower()}_{key}"] = sum(mass[n] * link[n][:, k] for n in names) / m
    total = model.total_mass
    cols["com_x"] = sum(mass[n] * link[n][:, 0] for n in hm.LINKS) / total
    cols["com_y"] = sum(mass[n] * link[n][:, 1] for n in hm.LINKS) / total
    px, py, lz = link_momenta(model, cols)
    cols["px"], cols["py"], cols["lz"] = px.sum(axis=0), py.sum(axis=0), lz.sum(axis=0)
    return cols
