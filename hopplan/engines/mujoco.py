"""The hop flown in MuJoCo: an engine for validation that shares no code with hopplan's simulators.

It shares only the geometry (the MJCF written from the HopModel, io/mjcf.py), the command
(commands.JointCommand) and the servo's torque-speed line (limits.torque_limits, a fact of
the hardware). Everything else is MuJoCo's: maximal coordinates, the grasp a weld that is
switched off at separation, a 0.25 ms RK4 step, and AB1's servo a PD loop in Python (the
torque held over each step, saturated by the torque-speed line).

The run starts with the stack at rest for `rest_s`, then the command's toss (the toss
clock is the recording clock minus `rest_s`). The gripper is commanded open when q4
reaches the release angle (the step is cut to land on it), or at a given time (a plan's
commands.csv, `reflight`), and the weld goes off `[gripper] latency_s` plus
`release_delay_s` later. The problem file's [physics] (a calibrated file's) lies under the
world (`with_problem`: it adds). Each effect of the diagnosis's library is physics here
(`World`), acting from t = 0 (the rest segment included):

- table_tilt: a gravity component (ax, ay) in the table plane on every body;
- drag: F = -c m v at each vehicle's CoM, its own velocity, in the toss too (the two
  vehicles' forces then also make a couple on the stack, as in hopplan's simulators). Not
  on each link: that would also damp each vehicle's spin, a torque the library leaves out;
- mass_error: the body link's mass (a ballast at its CoM: its inertia is unchanged);
- release_impulse: a force pair at J23 (+ on L2, - on L3) over IMPULSE_S after separation;
- release_delay: the weld switched off late;
- coupling_compliance: q6 a hinge spring-damper (q6_hold off);
- time_offset: the joint columns q4, q4_cmd recorded late;
- servo_gains (engine only): other PD gains than the problem's position_loop.

Three more are outside the diagnosis's library on purpose (`OUTSIDE_LIBRARY`): the diagnosis
must call them an unexplained mismatch, never a library effect:

- bowl: the table a shallow bowl of radius R, centred (cx_m, cy_m) from the stack's CoM at
  rest: an in-plane gravity component -g (p - c) / R on every body at its CoM (the tilt
  varies with position; none on the system CoM where the centre is on it);
- stiction: below speed_m_s a vehicle's pads grip: a friction force at its CoM of up to
  accel_m_s2 times its mass, against its velocity, that stops and then holds it;
- frame_offset: a vehicle's tracked frame (dx_m, dy_m) from its body's CoM, in the body
  frame: its recorded position is the CoM's plus the offset turned by the body's angle.

A recording is then measured (`Measurement`): a sample clock of 50-120 Hz whose stamps
jitter, dropped cells (a body's three columns together, q4 alone), mocap noise, and the
encoder quantised at the problem's resolution; written in the recording format with the
header a testbed would give (docs/recordings.md).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from hopplan.commands import JointCommand, SampledCommand, default_command
from hopplan.errors import InputError
from hopplan.io.mjcf import GRAVITY_M_S2, mjcf_xml
from hopplan.limits import torque_limits
from hopplan.model import BODY_LINK, LINKS, HopModel
from hopplan.problem import Problem

REST_S = 1.0  # the stack at rest before the toss [s]
# The engine's step (and its servo loop's period). At the MJCF's 1 ms an explicit PD loop on AB1's
# light arm after release is at the edge of stability (kd dt / I = 1.9 for Ames' 0.5 kg arm: it rings).
TIMESTEP_S = 2.5e-4
MAX_DURATION_S = 600.0  # a longer run is refused (memory: every step's state is kept)
IMPULSE_S = 0.004  # a release impulse acts as a constant force pair over this long after separation
QPOS = ("ab1_x", "ab1_y", "ab1_theta", "q4", "ab2_x", "ab2_y", "ab2_theta", "q6")  # the MJCF's qpos order
POSES = {"AB1": ("ab1_x", "ab1_y", "ab1_theta"), "AB2": ("ab2_x", "ab2_y", "ab2_theta")}
Command = JointCommand | SampledCommand  # a SampledCommand (a commands.csv) is flown with its open time
HOLD_S = 0.01  # stiction: below its speed a vehicle's velocity is taken out over about this long (capped)
# The engine's own effects (not the diagnosis library's): each parameter's (low, high) range, SI units;
# a parameter with a default in ENGINE_DEFAULTS may be left out. frame_offset also takes vehicle:AB1|AB2.
ENGINE_EFFECTS = {
    "servo_gains": {"kp": (0.0, 1e5), "kd": (0.0, 1e5)},
    "bowl": {"radius_m": (1.0, 1e7), "cx_m": (-10.0, 10.0), "cy_m": (-10.0, 10.0)},
    "stiction": {"speed_m_s": (0.0, 1.0), "accel_m_s2": (0.0, 1.0)},
    "frame_offset": {"dx_m": (-0.5, 0.5), "dy_m": (-0.5, 0.5)},
    "soft_weld": {"time_constant_s": (0.0, 1.0)},
}
ENGINE_DEFAULTS = {"cx_m": 0.0, "cy_m": 0.0, "dx_m": 0.0, "dy_m": 0.0}
OUTSIDE_LIBRARY = ("bowl", "stiction", "frame_offset")  # physics the diagnosis's library does not have
NOT_HERE = {"servo_slowdown": "its servo is a PD loop; give other gains with servo_gains=kp:..,kd:..",
            "grasp_compliance": "its grasp is a weld: soften it with soft_weld=time_constant_s:.."}


@dataclass(frozen=True)
class World:
    """What the engine's world has beyond the nominal model; the defaults are the nominal model."""

    tilt_m_s2: tuple[float, float] = (0.0, 0.0)  # in-plane gravity component
    drag_per_s: float = 0.0  # F = -c m v at each vehicle's CoM
    masses_kg: tuple[tuple[str, float], ...] = ()  # (link, mass) overrides
    release_impulse_n_s: tuple[float, float] = (0.0, 0.0)  # on AB1 (L2) at J23, the opposite on AB2 (L3)
    release_delay_s: float = 0.0  # the weld goes off this long after the gripper is commanded open
    q6_spring: tuple[float, float] | None = None  # (k [N m/rad], c [N m s/rad]); None: q6 held
    gains: tuple[float, float] | None = None  # (kp [N m/rad], kd [N m s/rad]); None: the problem's
    joint_delay_s: float = 0.0  # the joint columns are this late against the mocap clock
    bowl: tuple[float, float, float] | None = None  # (radius [m], centre x, y [m] from the stack's CoM at rest)
    stiction: tuple[float, float] | None = None  # (speed [m/s] below which it grips, its most decel. [m/s^2])
    frame_offsets_m: tuple[tuple[str, float, float], ...] = ()  # (vehicle, dx, dy): tracked frame from the CoM
    weld_s: float | None = None  # the welds' (grasp, q6 hold) time constant [s]; None: two steps, as stiff as can be


@dataclass(frozen=True)
class Measurement:
    """How a recording is measured: sample clock, stamp jitter, dropped cells, noise."""

    rate_hz: float = 100.0
    jitter_s: float = 0.0  # each stamp off its sample instant by U(-jitter, jitter)
    drop_fraction: float = 0.0  # each body's sample (and each q4 cell) dropped with this probability
    position_noise_m: float = 0.5e-3
    angle_noise_rad: float = 0.003

    def check(self) -> None:
        if not 1.0 <= self.rate_hz <= 1000.0:
            raise InputError(f"--measure rate_hz = {self.rate_hz:g}: give 1 to 1000 Hz")
        if not 0.0 <= self.jitter_s < 0.4 / self.rate_hz:
            raise InputError(f"--measure jitter_ms = {self.jitter_s * 1e3:g}: give 0 to below "
                             f"{0.4e3 / self.rate_hz:.3g} ms (0.4 of the sample interval)")
        if not 0.0 <= self.drop_fraction <= 0.1:
            raise InputError(f"--measure drop = {self.drop_fraction:g}: give a fraction of 0 to 0.1")
        if not (0.0 <= self.position_noise_m <= 0.05 and 0.0 <= self.angle_noise_rad <= 0.5):
            raise InputError("--measure: position_mm must be 0 to 50 and angle_rad 0 to 0.5")


MEASURE_KEYS = {"rate_hz": ("rate_hz", 1.0), "jitter_ms": ("jitter_s", 1e-3), "drop": ("drop_fraction", 1.0),
                "position_mm": ("position_noise_m", 1e-3), "angle_rad": ("angle_noise_rad", 1.0)}


def parse_measurement(spec: str | None) -> Measurement:
    """'rate_hz:62.5,jitter_ms:1,drop:0.02,position_mm:1,angle_rad:0.005' (any of them; defaults otherwise)."""
    values: dict[str, float] = {}
    for item in (x.strip() for x in (spec or "").split(",")):
        if not item:
            continue
        key, _, raw = item.partition(":")
        if key not in MEASURE_KEYS:
            raise InputError(f"--measure {spec!r}: unknown key {key!r}; keys are {', '.join(MEASURE_KEYS)}")
        try:
            x = float(raw)
        except ValueError:
            raise InputError(f"--measure {spec!r}: {key} = {raw!r} is not a number") from None
        if not math.isfinite(x):
            raise InputError(f"--measure {spec!r}: {key} = {raw!r} is not a finite number")
        field, unit = MEASURE_KEYS[key]
        values[field] = x * unit
    m = Measurement(**values)
    m.check()
    return m


def _change(world: World, name: str, v: dict[str, float], vehicle: str | None) -> dict:
    """The World fields that effect `name` with values `v` sets."""
    if name == "mass_error":
        return {"masses_kg": (*world.masses_kg, (BODY_LINK[vehicle], v["mass_kg"]))}
    return {
        "table_tilt": lambda: {"tilt_m_s2": (v["ax"], v["ay"])},
        "drag": lambda: {"drag_per_s": v["c"]},
        "release_impulse": lambda: {"release_impulse_n_s": (v["jx"], v["jy"])},
        "release_delay": lambda: {"release_delay_s": v["dt"]},
        "coupling_compliance": lambda: {"q6_spring": (v["k"], v["c"])},
        "time_offset": lambda: {"joint_delay_s": v["dt"]},
        "servo_gains": lambda: {"gains": (v["kp"], v["kd"])},
        "bowl": lambda: {"bowl": (v["radius_m"], v["cx_m"], v["cy_m"])},
        "stiction": lambda: {"stiction": (v["speed_m_s"], v["accel_m_s2"])},
        "frame_offset": lambda: {"frame_offsets_m": (*world.frame_offsets_m, (vehicle, v["dx_m"], v["dy_m"]))},
        "soft_weld": lambda: {"weld_s": v["time_constant_s"]},
    }[name]()


def world_of(effects: list) -> World:
    """The World with these effects: (Effect, values) pairs of the diagnosis's library, or
    (name, values) for the engine's own (`ENGINE_EFFECTS`; `parse_effect` gives either)."""
    w = World()
    for effect, values in effects:
        name = effect if isinstance(effect, str) else effect.name
        if name in NOT_HERE:
            raise InputError(f"--effect {name}: the mujoco engine has no such effect ({NOT_HERE[name]})")
        vehicle = values.get("vehicle") if isinstance(effect, str) else effect.vehicle
        w = dataclasses.replace(w, **_change(w, name, values, vehicle))
    return w


def parse_effect(spec: str, model: HopModel) -> tuple:
    """An --effect spec for this engine: the library's (effects.parse) or one of the engine's own,
    e.g. 'servo_gains=kp:120,kd:6', 'bowl=radius_m:2000', 'stiction=speed_m_s:0.03,accel_m_s2:0.01',
    'frame_offset=vehicle:AB1,dx_m:0.01', 'soft_weld=time_constant_s:0.02'."""
    name, _, body = spec.partition("=")
    name = name.strip()
    if name not in ENGINE_EFFECTS:
        from hopplan.diagnose.effects import parse

        return parse(spec, model)
    ranges = ENGINE_EFFECTS[name]
    usage = (f"--effect {spec!r}: give {name}=" + ("vehicle:AB1|AB2," if name == "frame_offset" else "")
             + ",".join(f"{k}:{k.split('_')[0].upper()}" for k in ranges) + " ("
             + "; ".join(f"{lo:g} < {k} < {hi:g}" for k, (lo, hi) in ranges.items())
             + (f"; {', '.join(k for k in ranges if k in ENGINE_DEFAULTS)} may be left out" if
                any(k in ENGINE_DEFAULTS for k in ranges) else "") + ")")
    values: dict = {}
    for item in (x.strip() for x in body.split(",") if x.strip()):
        key, _, raw = (x.strip() for x in item.partition(":"))
        if key == "vehicle" and name == "frame_offset":
            values[key] = raw
            continue
        if key not in ranges:
            raise InputError(usage)
        try:
            values[key] = float(raw)
        except ValueError:
            raise InputError(f"--effect {spec!r}: {key} = {raw!r} is not a number") from None
    values = {**{k: ENGINE_DEFAULTS[k] for k in ranges if k in ENGINE_DEFAULTS}, **values}
    vehicle_ok = name != "frame_offset" or values.get("vehicle") in POSES
    if set(values) - {"vehicle"} != set(ranges) or not vehicle_ok or not all(
            lo < values[k] < hi for k, (lo, hi) in ranges.items()):
        raise InputError(usage)
    return name, values


@dataclass(frozen=True)
class Launch:
    """A vehicle at separation: its CoM velocity [m/s] and its body's spin [rad/s] (table frame)."""

    velocity_m_s: tuple[float, float]
    spin_rad_s: float


@dataclass(frozen=True, eq=False)
class Flight:
    """One run: every step's time [s] (recording clock), qpos (QPOS order) and qvel, and the release."""

    t: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    rest_s: float
    release_time_s: float  # the gripper commanded open: q4 at the release angle
    separation_time_s: float  # the weld switched off
    ab1: Launch
    ab2: Launch
    mj_model: mujoco.MjModel

    def column(self, name: str, t: np.ndarray) -> np.ndarray:
        """A qpos column (QPOS names) at times t [s], interpolated between steps."""
        return np.interp(t, self.t, self.qpos[:, QPOS.index(name)])

    def com(self, link: str, t: np.ndarray) -> np.ndarray:
        """(N, 2): the CoM [m] of the subtree at body `link` (L1: AB1's vehicle, L4: AB2's) at the steps
        nearest times t [s]."""
        m, d = self.mj_model, mujoco.MjData(self.mj_model)
        body = m.body(link).id
        out = np.empty((np.size(t), 2))
        for k, i in enumerate(np.clip(np.searchsorted(self.t, t), 0, self.t.size - 1)):
            d.qpos[:] = self.qpos[i]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            out[k] = d.subtree_com[body][:2]
        return out

    def momentum(self) -> np.ndarray:
        """(N, 3): the system's linear momentum (x, y) [N s] and angular momentum about its CoM [N m s]."""
        m, d = self.mj_model, mujoco.MjData(self.mj_model)
        total = float(m.body_subtreemass[0])
        out = np.empty((self.t.size, 3))
        for k in range(self.t.size):
            d.qpos[:], d.qvel[:] = self.qpos[k], self.qvel[k]
            mujoco.mj_forward(m, d)
            mujoco.mj_subtreeVel(m, d)
            out[k] = (total * d.subtree_linvel[0][0], total * d.subtree_linvel[0][1], d.subtree_angmom[0][2])
        return out


def build(model: HopModel, world: World, start_rad: float,
          timestep_s: float = TIMESTEP_S) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The MuJoCo model of the set-up with the world's physics, and its data at the stack's rest.

    The grasp and q6_hold are as stiff as MuJoCo allows at this step (a time constant of two
    steps; the exported file's 2 ms is that for its 1 ms step): a softer weld is a compliance in
    series with a q6 spring that its ringing works through and that gives its state back to the
    vehicles at separation (with the file's 2 ms at 0.25 ms steps a k = 36 N m/rad, c = 0.23 N m s/rad
    spring left AB2 spinning 1.5e-3 faster than the reference simulator; now 6e-4). The world's
    `weld_s` softens them (soft_weld: MuJoCo's default is 0.02 s, a grasp that gives)."""
    m = mujoco.MjModel.from_xml_string(mjcf_xml(model, start_rad))
    m.eq_solref[:, 0] = 2.0 * timestep_s if world.weld_s is None else world.weld_s
    ax, ay = world.tilt_m_s2
    m.opt.gravity[:] = (ax, ay, -math.sqrt(max(GRAVITY_M_S2**2 - ax * ax - ay * ay, 0.0)))
    for link, kg in world.masses_kg:
        m.body_mass[m.body(link).id] = kg
    if world.q6_spring is not None:
        k, c = world.q6_spring
        m.eq_active0[m.equality("q6_hold").id] = 0
        m.jnt_stiffness[m.joint("q6").id] = k
        m.dof_damping[m.joint("q6").dofadr[0]] = c
    d = mujoco.MjData(m)
    mujoco.mj_setConst(m, d)  # masses changed: the derived constants (subtree masses, weights) too
    mujoco.mj_resetDataKeyframe(m, d, m.key("start").id)
    mujoco.mj_forward(m, d)
    return m, d


def with_problem(world: World, problem: Problem) -> World:
    """The world on top of the problem file's [physics] (a calibrated file's tilt, drag, release
    impulse, q6 spring): numbers and vectors add, a q6 spring of the world's own replaces the file's."""
    p = problem.physics
    return dataclasses.replace(
        world, tilt_m_s2=tuple(a + b for a, b in zip(world.tilt_m_s2, p.tilt_m_s2, strict=True)),
        drag_per_s=world.drag_per_s + p.drag_per_s,
        release_impulse_n_s=tuple(a + b for a, b in zip(world.release_impulse_n_s, p.release_impulse_n_s, strict=True)),
        q6_spring=world.q6_spring or p.q6_spring)


class _Run:
    """One flight in progress: the MuJoCo model and data, the servo, the world's forces, the release."""

    def __init__(self, model: HopModel, command: Command, world: World, rest_s: float,
                 open_time_s: float | None, timestep_s: float) -> None:
        world = with_problem(world, model.problem)
        m, d = build(model, world, command.start_rad, timestep_s)
        self.m, self.d = m, d
        self.command, self.world, self.rest_s = command, world, rest_s
        self.open_s = None if open_time_s is None else rest_s + open_time_s  # recording clock
        self.parting_s = model.problem.gripper.latency_s + world.release_delay_s  # open command to separation
        loop = model.problem.servo.position_loop
        self.spec = model.problem.servo
        self.gains = world.gains or (loop.kp_n_m_rad, loop.kd_n_m_s_rad)
        self.iq, self.iv = int(m.joint("q4").qposadr[0]), int(m.joint("q4").dofadr[0])
        self.grasp = m.equality("grasp").id
        self.bodies = {n: m.body(n).id for n in LINKS}
        self.j23 = {"L2": np.array([*model.anchors["L2"][1], 0.0]), "L3": np.array([*model.anchors["L3"][0], 0.0])}
        # Drag on each vehicle's tree (body L1 or L4 and its arm) at that tree's CoM.
        self.drag = [(m.body(n).id, world.drag_per_s * float(m.body_subtreemass[m.body(n).id])) for n in ("L1", "L4")]
        self.force = np.array([*world.release_impulse_n_s, 0.0]) / IMPULSE_S
        self.masses = {b: float(m.body_mass[b]) for b in self.bodies.values()}
        if world.bowl is not None:  # the bowl's centre, from the stack's CoM at rest
            self.bowl_centre = d.subtree_com[0][:2] + np.array(world.bowl[1:])
        self.release_s = self.separation_s = math.inf
        self.launch: dict[str, Launch] = {}

    def step_length(self, h: float) -> float:
        """The next step, cut to land on the open command (its time, or the release angle), the
        separation and the impulse's end."""
        d, sign = self.d, self.command.direction
        t, q, qd = d.time, d.qpos[self.iq], d.qvel[self.iv]
        if self.open_s is not None and self.release_s == math.inf:
            h = min(h, max(self.open_s - t, 1e-9))
        elif self.release_s == math.inf and t >= self.rest_s and qd * sign > 0:
            gap = (self.command.release_rad - q) * sign
            if gap <= qd * sign * h:
                h = max(gap / (qd * sign), 1e-9)
        if self.separation_s > t + 1e-12:
            return min(h, self.separation_s - t)
        if np.any(self.force) and t < self.separation_s + IMPULSE_S - 1e-12:
            return min(h, self.separation_s + IMPULSE_S - t)
        return h

    def kicking(self, t: float) -> bool:
        """Whether the release impulse acts at time t."""
        return bool(np.any(self.force)) and self.separation_s <= t + 1e-12 < self.separation_s + IMPULSE_S

    def actuate(self) -> None:
        """The servo's torque and the world's forces for the next step (held over it)."""
        m, d = self.m, self.d
        q, qd = d.qpos[self.iq], d.qvel[self.iv]
        q_cmd, qd_cmd, _ = self.command.at(d.time - self.rest_s)
        lo, hi = torque_limits(self.spec, qd)
        kp, kd = self.gains
        d.ctrl[0] = min(max(kp * (q_cmd - q) + kd * (qd_cmd - qd), lo), hi)
        d.qfrc_applied[:] = 0.0
        w = self.world
        if w.drag_per_s or w.stiction is not None:
            mujoco.mj_subtreeVel(m, d)
        if w.drag_per_s:
            for body, cm in self.drag:  # at the vehicle's CoM, a point carried by its body link
                mujoco.mj_applyFT(m, d, -cm * d.subtree_linvel[body], np.zeros(3), d.subtree_com[body], body,
                                  d.qfrc_applied)
        if w.stiction is not None:  # below its speed, each vehicle's pads grip: stopped, then held
            grip, most = w.stiction
            for body, _ in self.drag:
                v = d.subtree_linvel[body].copy()
                v[2] = 0.0
                speed = float(np.linalg.norm(v))
                if 0.0 < speed < grip:
                    force = -float(m.body_subtreemass[body]) * min(most, speed / HOLD_S) * v / speed
                    mujoco.mj_applyFT(m, d, force, np.zeros(3), d.subtree_com[body], body, d.qfrc_applied)
        if w.bowl is not None:  # -g (p - c) / R on every body at its CoM
            for b, kg in self.masses.items():
                pull = np.zeros(3)
                pull[:2] = -kg * GRAVITY_M_S2 / w.bowl[0] * (d.xipos[b][:2] - self.bowl_centre)
                mujoco.mj_applyFT(m, d, pull, np.zeros(3), d.xipos[b], b, d.qfrc_applied)
        if self.kicking(d.time):
            for link, sign in (("L2", 1.0), ("L3", -1.0)):
                b = self.bodies[link]
                at = d.xpos[b] + d.xmat[b].reshape(3, 3) @ self.j23[link]
                mujoco.mj_applyFT(m, d, sign * self.force, np.zeros(3), at, b, d.qfrc_applied)

    def after_step(self) -> None:
        """The gripper commanded open (at its time, or at the release angle); the weld off at
        separation, [gripper] latency_s plus the world's release delay later."""
        m, d, command = self.m, self.d, self.command
        if self.open_s is not None:
            reached = d.time >= self.open_s - 1e-12
        else:
            reached = d.time >= self.rest_s and (d.qpos[self.iq] - command.release_rad) * command.direction >= -1e-9
        if self.release_s == math.inf and reached:
            self.release_s, self.separation_s = d.time, d.time + self.parting_s
        if d.eq_active[self.grasp] and d.time >= self.separation_s - 1e-12:
            d.eq_active[self.grasp] = 0
            mujoco.mj_forward(m, d)
            mujoco.mj_subtreeVel(m, d)
            self.launch = {v: Launch(tuple(d.subtree_linvel[self.bodies[body]][:2]), float(d.qvel[k]))
                           for v, body, k in (("AB1", "L1", 2), ("AB2", "L4", 6))}


def fly(model: HopModel, command: Command, world: World = World(), *, rest_s: float = REST_S,
        duration_s: float | None = None, timestep_s: float = TIMESTEP_S, open_time_s: float | None = None) -> Flight:
    """Rest `rest_s`, fly `command` through the PD servo, command the gripper open when q4 reaches
    the release angle (or at `open_time_s` on the toss clock, as a commands.csv says), part the
    vehicles [gripper] latency_s (and the world's release delay) later, coast to
    `rest_s + duration_s` (default the problem's [defaults.simulate] duration)."""
    if duration_s is None:
        duration_s = model.problem.defaults.simulate.duration_s
    run = _Run(model, command, world, rest_s, open_time_s, timestep_s)
    m, d = run.m, run.d
    t_end = rest_s + duration_s
    times, qpos, qvel = [d.time], [d.qpos.copy()], [d.qvel.copy()]
    while d.time < t_end - 1e-9:
        m.opt.timestep = run.step_length(min(timestep_s, t_end - d.time))
        run.actuate()
        mujoco.mj_step(m, d)
        times.append(d.time)
        qpos.append(d.qpos.copy())
        qvel.append(d.qvel.copy())
        run.after_step()
    m.opt.timestep = timestep_s
    if not run.launch:
        raise InputError(f"the mujoco engine's vehicles did not part within {duration_s:g} s (q4 never reached "
                         "the release angle, or the gripper opens too late)")
    return Flight(np.array(times), np.array(qpos), np.array(qvel), rest_s, run.release_s, run.separation_s,
                  run.launch["AB1"], run.launch["AB2"], m)


def exact_columns(command: Command, flight: Flight, world: World, instants: np.ndarray) -> dict[str, np.ndarray]:
    """The recording's columns at `instants` [s] as a perfect instrument gives them: each tracked
    frame's pose (a frame offset's included), q4 unquantised and q4_cmd, the joint columns on their
    (late) clock. `measure` adds the testbed's artefacts; the engine study compares two flights so."""
    offsets = {vehicle: (dx, dy) for vehicle, dx, dy in world.frame_offsets_m}
    cols: dict[str, np.ndarray] = {}
    for vehicle, names in POSES.items():
        tracked = {name: flight.column(name, instants) for name in names}
        if vehicle in offsets:  # the tracked frame's origin: the CoM plus the offset turned by the body's angle
            (dx, dy), th = offsets[vehicle], tracked[names[2]]
            tracked[names[0]] = tracked[names[0]] + dx * np.cos(th) - dy * np.sin(th)
            tracked[names[1]] = tracked[names[1]] + dx * np.sin(th) + dy * np.cos(th)
        cols.update(tracked)
    late = np.clip(instants - world.joint_delay_s, 0.0, flight.t[-1])
    cols["q4"] = flight.column("q4", late)
    cols["q4_cmd"] = np.array([command.at(x - flight.rest_s)[0] for x in late])
    return cols


def measure(model: HopModel, command: JointCommand, flight: Flight, world: World, measurement: Measurement,
            seed: int) -> dict[str, np.ndarray]:
    """Recording columns of a flight: t, poses, q4 (encoder), q4_cmd, measured per `measurement`."""
    rng = np.random.default_rng(seed)
    mm = measurement
    instants = np.arange(0.0, flight.t[-1] + 1e-9, 1.0 / mm.rate_hz)
    cols: dict[str, np.ndarray] = {"t": instants + rng.uniform(-mm.jitter_s, mm.jitter_s, instants.size)}
    cols["t"][0] = max(cols["t"][0], 0.0)
    exact = exact_columns(command, flight, world, instants)
    for names in POSES.values():
        dropped = rng.random(instants.size) < mm.drop_fraction
        for name, noise in zip(names, (mm.position_noise_m, mm.position_noise_m, mm.angle_noise_rad)):
            x = exact[name] + rng.normal(0.0, noise, instants.size)
            cols[name] = np.where(dropped, np.nan, x)
    res = math.radians(model.problem.servo.encoder_resolution_deg)
    q4 = np.round(exact["q4"] / res) * res
    cols["q4"] = np.where(rng.random(instants.size) < mm.drop_fraction, np.nan, q4)
    cols["q4_cmd"] = exact["q4_cmd"]
    return cols


def synthesize(model: HopModel, effects: list, seed: int, *, duration_s: float | None = None,
               measurement: Measurement = Measurement(), rest_s: float = REST_S) -> tuple[dict, dict]:
    """Recording columns and header of one run in MuJoCo with `effects` (see `world_of`)."""
    command = default_command(model.problem)
    world = world_of(effects)
    measurement.check()
    if duration_s is not None and not (math.isfinite(duration_s) and 0.0 < duration_s <= MAX_DURATION_S):
        raise InputError(f"duration {duration_s:g} s: give a positive number of seconds, at most "
                         f"{MAX_DURATION_S:g} s")
    if seed < 0:
        raise InputError(f"--seed {seed}: give a seed of 0 or more")
    flight = fly(model, command, world, rest_s=rest_s, duration_s=duration_s)
    if flight.release_time_s + 1.0 / measurement.rate_hz > flight.t[-1]:
        raise InputError(f"duration: the recording would end before the release ({flight.release_time_s:.3f} s); "
                         "give a longer --duration")
    cols = measure(model, command, flight, world, measurement, seed)
    return cols, {**header(model, flight), "source": f"hopplan synth --engine mujoco (seed {seed})"}


def header(model: HopModel, flight: Flight) -> dict[str, str]:
    """A recording's header for a flight of the problem's default command (RECORDINGS.md)."""
    d = model.problem.defaults.simulate
    return {"problem": model.problem.name, "start_angle_deg": f"{d.start_angle_deg:g}",
            "release_angle_deg": f"{d.release_angle_deg:g}", "release_time": f"{flight.release_time_s:.4f}"}
