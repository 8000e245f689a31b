"""Problem files: the vehicles, limits, servo and command defaults of one hop set-up.

A problem file is TOML (see problems/). It is validated on load; anything wrong
is one `InputError` line that names the file and the field. Angles are written
in degrees in the file (keys end in `_deg`) and held in radians here.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from hopplan.errors import InputError
from hopplan.io.output import check_input
from hopplan.servo import SERVOS, servo_names

# Physical ranges of the numbers in a problem file (docs/problem-file.md). Every number must also be finite.
MAX_MASS_KG = 1000.0
MAX_LENGTH_M = 10.0  # link lengths, widths, mount and tracking offsets
MAX_INERTIA_KG_M2 = 1000.0
MAX_ANGLE_DEG = 360.0  # joint limits, angles and headings: |value| at most one turn
MAX_POSITION_M = 1000.0  # the initial pose on the table
MAX_SPEED_RAD_S = 100.0  # joint speeds and rate limits
MAX_TORQUE_N_M = 1000.0
MAX_GAIN_N_M_S_RAD = 1000.0  # velocity gains (rate loop K4, PD kd)
MAX_RATE_HZ = 10_000.0  # command and output sample rates
MAX_DURATION_S = 3600.0  # a run, simulated or synthesized
MAX_ROWS = 1_000_000  # samples of one output table (duration x rate)
MAX_TILT_M_S2 = 0.1  # [physics] tilt per axis: g sin(0.6 deg), far past a levelled air-bearing table
MAX_DRAG_PER_S = 2.0  # [physics] drag: a speed halved in 0.35 s, far past an air bearing's
MAX_IMPULSE_N_S = 0.5  # [physics] release impulse per axis: alone it would send a 10 kg body at 5 cm/s
MAX_STIFFNESS_N_M_RAD = 1e5  # [physics] q6 spring
MAX_DAMPING_N_M_S_RAD = 100.0
MAX_LATENCY_S = 1.0  # [gripper] latency_s

Positive = Annotated[float, Field(gt=0)]
Mass = Annotated[float, Field(gt=0, le=MAX_MASS_KG)]
Length = Annotated[float, Field(gt=0, le=MAX_LENGTH_M)]
Offset = Annotated[float, Field(ge=-MAX_LENGTH_M, le=MAX_LENGTH_M)]
Inertia = Annotated[float, Field(gt=0, le=MAX_INERTIA_KG_M2)]
Angle = Annotated[float, Field(ge=-MAX_ANGLE_DEG, le=MAX_ANGLE_DEG)]
SmallAngle = Annotated[float, Field(gt=0, le=10.0)]  # encoder resolution [deg]
Speed = Annotated[float, Field(gt=0, le=MAX_SPEED_RAD_S)]
Torque = Annotated[float, Field(ge=0, le=MAX_TORQUE_N_M)]
Gain = Annotated[float, Field(ge=0, le=MAX_GAIN_N_M_S_RAD)]
Rate = Annotated[float, Field(gt=0, le=MAX_RATE_HZ)]
Duration = Annotated[float, Field(gt=0, le=MAX_DURATION_S)]
Vec2 = Annotated[tuple[Offset, Offset], Field(strict=False)]  # TOML gives lists
Vec3 = Annotated[tuple[Offset, Offset, Offset], Field(strict=False)]
Axis = Annotated[tuple[float, float, float], Field(strict=False)]  # a direction: only its sense counts


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


class ArmLink(_Spec):
    """An arm link past a proximal joint: joints at (-l/2, 0) and (+l/2, 0) from its CoM."""

    length_m: Length
    mass_kg: Mass
    inertia_kg_m2: Inertia
    width_m: Length = 0.03


class BodyLink(_Spec):
    """A vehicle body; its joint sits at (+-l/2, 0) + joint_offset_m from its CoM (Eq. 12)."""

    length_m: Length
    mass_kg: Mass
    inertia_kg_m2: Inertia
    width_m: Length | None = None
    joint_offset_m: Vec2 = (0.0, 0.0)


class Links(_Spec):
    """The four links: L1 AB1's body, L2 AB1's arm, L3 AB2's arm, L4 AB2's body."""

    L1: BodyLink
    L2: ArmLink
    L3: ArmLink
    L4: BodyLink


class JointSpec(_Spec):
    """One joint's limits and initial angle [deg in the file]."""

    lower_deg: Angle = -180.0
    upper_deg: Angle = 180.0
    initial_deg: Angle = 0.0

    @model_validator(mode="after")
    def _ordered(self) -> JointSpec:
        if self.lower_deg >= self.upper_deg:
            raise ValueError(f"lower_deg {self.lower_deg} must be below upper_deg {self.upper_deg}")
        if not self.lower_deg <= self.initial_deg <= self.upper_deg:
            raise ValueError(
                f"initial_deg {self.initial_deg} is outside [{self.lower_deg}, {self.upper_deg}]"
            )
        return self

    @property
    def lower(self) -> float:
        """Lower limit [rad]."""
        return math.radians(self.lower_deg)

    @property
    def upper(self) -> float:
        """Upper limit [rad]."""
        return math.radians(self.upper_deg)

    @property
    def initial(self) -> float:
        """Initial angle [rad]."""
        return math.radians(self.initial_deg)


class Joints(_Spec):
    """q4 AB1's proximal joint (the toss), q5 the grasp, q6 AB2's proximal joint."""

    q4: JointSpec
    q5: JointSpec = JointSpec()
    q6: JointSpec = JointSpec()


class Pose(_Spec):
    """AB1 body (L1) pose in the table frame before the toss."""

    x_m: Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)] = 0.0
    y_m: Annotated[float, Field(ge=-MAX_POSITION_M, le=MAX_POSITION_M)] = 0.0
    theta_deg: Angle = 0.0


class RateLoop(_Spec):
    """The paper's toss model (Eq. 16-18): f4 = K4 (w_max - q4dot), static friction, damping."""

    gain_n_m_s_rad: Annotated[float, Field(gt=0, le=MAX_GAIN_N_M_S_RAD)]
    max_rate_rad_s: Speed
    static_friction_n_m: Torque = 0.0
    viscous_damping_n_m_s_rad: Gain = 0.0


class PositionLoop(_Spec):
    """A PD position loop on the setpoint, saturated by the motor's torque-speed curve."""

    kp_n_m_rad: Positive  # at most stall_torque_n_m / encoder_resolution (Servo)
    kd_n_m_s_rad: Gain


class Servo(_Spec):
    """The proximal-joint servo (Dynamixel MX-106) and the model that stands for it."""

    model: str = "position_loop"  # a name in the servo registry (hopplan.servo.SERVOS)
    no_load_speed_rad_s: Speed
    stall_torque_n_m: Annotated[float, Field(gt=0, le=MAX_TORQUE_N_M)]
    gear_ratio: Annotated[float, Field(gt=0, le=10_000.0)] = 225.0
    encoder_resolution_deg: SmallAngle = 0.088
    backlash_deg: Annotated[float, Field(ge=0, le=10.0)] = 0.33
    rate_loop: RateLoop
    position_loop: PositionLoop

    @field_validator("model")
    @classmethod
    def _registered(cls, name: str) -> str:
        if name not in SERVOS:
            raise ValueError(f"unknown servo model {name!r}; choose one of {servo_names()}")
        return name

    @model_validator(mode="after")
    def _gain(self) -> Servo:
        # Past this gain one encoder count of error already asks for the stall torque: the loop is
        # bang-bang, and the stiff integration would not finish.
        most = self.stall_torque_n_m / math.radians(self.encoder_resolution_deg)
        if self.position_loop.kp_n_m_rad > most:
            raise ValueError(f"position_loop.kp_n_m_rad = {self.position_loop.kp_n_m_rad:g} N m/rad is above "
                             f"stall_torque_n_m / encoder_resolution = {most:.0f} N m/rad, where one encoder "
                             f"count already asks for the stall torque")
        return self


class Command(_Spec):
    """Limits and rate of the jerk-limited setpoint sent to the servo (Ruckig)."""

    max_velocity_rad_s: Speed
    max_acceleration_rad_s2: Annotated[float, Field(gt=0, le=1e4)]
    max_jerk_rad_s3: Annotated[float, Field(gt=0, le=1e6)]
    rate_hz: Rate = 100.0


class Gripper(_Spec):
    """AB1's gripper on the handrail: how long it takes to let go."""

    latency_s: Annotated[float, Field(ge=0, le=MAX_LATENCY_S)] = 0.0  # from the open command to separation


Tilt = Annotated[float, Field(ge=-MAX_TILT_M_S2, le=MAX_TILT_M_S2)]
Impulse = Annotated[float, Field(ge=-MAX_IMPULSE_N_S, le=MAX_IMPULSE_N_S)]


class PhysicsSpec(_Spec):
    """What the testbed adds to the rigid, level, frictionless model (hopplan.scenario.Physics reads it):
    written by `hopplan diagnose --calibrated` from a recording, or by hand."""

    tilt_m_s2: Annotated[tuple[Tilt, Tilt], Field(strict=False)] = (0.0, 0.0)  # (ax, ay) on every body
    drag_per_s: Annotated[float, Field(ge=0, le=MAX_DRAG_PER_S)] = 0.0  # F = -c m v on each vehicle
    release_impulse_n_s: Annotated[tuple[Impulse, Impulse], Field(strict=False)] = (0.0, 0.0)  # on AB1
    q6_stiffness_n_m_rad: Annotated[float, Field(gt=0, le=MAX_STIFFNESS_N_M_RAD)] | None = None  # None: rigid
    q6_damping_n_m_s_rad: Annotated[float, Field(ge=0, le=MAX_DAMPING_N_M_S_RAD)] = 0.0

    @model_validator(mode="after")
    def _spring(self) -> PhysicsSpec:
        if self.q6_stiffness_n_m_rad is None and self.q6_damping_n_m_s_rad != 0.0:
            raise ValueError("q6_damping_n_m_s_rad needs q6_stiffness_n_m_rad (without it q6 is rigid)")
        return self

    @property
    def q6_spring(self) -> tuple[float, float] | None:
        """(k [N m/rad], c [N m s/rad]) of q6, None where it is rigid."""
        k = self.q6_stiffness_n_m_rad
        return None if k is None else (k, self.q6_damping_n_m_s_rad)


class SimulateDefaults(_Spec):
    """The nominal command and run of `hopplan simulate` (and of synth, sweep and diagnose)."""

    start_angle_deg: Angle
    release_angle_deg: Angle
    release_rate_deg_s: Annotated[float, Field(gt=0, le=math.degrees(MAX_SPEED_RAD_S))]
    duration_s: Duration = 20.0
    output_rate_hz: Rate = 100.0

    @model_validator(mode="after")
    def _rows(self) -> SimulateDefaults:
        check_run_length(self.duration_s, self.output_rate_hz, "duration_s")
        return self


class PlanDefaults(_Spec):
    """The planner's acceptance tolerances, its mesh, and how long the verified hop is written."""

    speed_tolerance_frac: Annotated[float, Field(gt=0, le=1)] = 0.005  # |simulated - target| / target speed
    direction_tolerance_deg: Annotated[float, Field(gt=0, le=180)] = 0.3  # launch direction from the target's
    # the same, for the worst member of the servo family (hopplan.plan.robust)
    family_speed_tolerance_frac: Annotated[float, Field(gt=0, le=1)] = 0.015
    family_direction_tolerance_deg: Annotated[float, Field(gt=0, le=180)] = 1.0
    nodes: Annotated[int, Field(ge=4, le=1000)] = 30  # collocation intervals over the toss
    duration_s: Duration = 20.0  # the verified hop is flown and written this long after release


class Defaults(_Spec):
    """Per-command defaults."""

    simulate: SimulateDefaults
    plan: PlanDefaults = PlanDefaults()


class VehicleTracking(_Spec):
    """Where a testbed's tracked frame of one vehicle (bag pose, mocap rigid body) sits on its body link.

    All three vectors are in the tracked frame's axes.
    """

    com_offset_m: Vec3 = (0.0, 0.0, 0.0)  # tracked-frame origin -> body link CoM
    link_x_axis: Axis = (1.0, 0.0, 0.0)  # the body link's x axis (docs/physics.md link frame)
    proximal_axis: Axis = (0.0, 0.0, 1.0)  # the vehicle's proximal joint axis (right-hand positive)

    @model_validator(mode="after")
    def _axes(self) -> VehicleTracking:
        x, n = self.link_x_axis, self.proximal_axis
        for name, v in (("link_x_axis", x), ("proximal_axis", n)):
            if math.hypot(*v) < 1e-9:
                raise ValueError(f"{name} must not be zero")
        if abs(sum(a * b for a, b in zip(x, n, strict=True))) > 0.99 * math.hypot(*x) * math.hypot(*n):
            raise ValueError("link_x_axis must lie across proximal_axis (the link turns about that axis)")
        return self


class Tracking(_Spec):
    """What `hopplan import` needs to turn testbed data (bags, motion capture) into a recording."""

    # Each vehicle's tracked frame; left out: the importer's (an Astrobee's body frame for bags,
    # the axis the bodies turn about for motion capture).
    ab1: VehicleTracking | None = None
    ab2: VehicleTracking | None = None
    proximal_joint: str = "top_aft_arm_proximal_joint"  # AB1's q4 in /joint_states and /joint_goals
    gripper_joint: str = "top_aft_gripper_joint"  # AB1's gripper in /joint_goals (the arm behaviour's name)
    joint_sign: Literal[-1, 1] = 1  # q4 = joint_sign * telemetry angle + joint_offset_deg
    joint_offset_deg: Angle = 0.0


class Problem(_Spec):
    """One hop set-up: two vehicles, their joint limits, the servo and command defaults."""

    name: str
    description: str = ""
    sources: str = ""
    links: Links
    joints: Joints
    initial_pose: Pose = Pose()
    servo: Servo
    command: Command
    gripper: Gripper = Gripper()
    physics: PhysicsSpec = PhysicsSpec()
    defaults: Defaults
    tracking: Tracking = Tracking()
    path: Path | None = Field(default=None, exclude=True)

    @model_validator(mode="after")
    def _angles_in_limits(self) -> Problem:
        q4 = self.joints.q4
        for key in ("start_angle_deg", "release_angle_deg"):
            value = getattr(self.defaults.simulate, key)
            if not q4.lower_deg <= value <= q4.upper_deg:
                raise ValueError(
                    f"defaults.simulate.{key} = {value} is outside the q4 joint limits "
                    f"[{q4.lower_deg}, {q4.upper_deg}] deg"
                )
        return self

    @property
    def label(self) -> str:
        """The file for messages (or the problem's name if it was not read from one)."""
        return str(self.path) if self.path else self.name

    def check_q4(self, angle_rad: float, what: str) -> None:
        """Raise an InputError naming `what` if a q4 angle is outside the joint limits."""
        q4 = self.joints.q4
        if not q4.lower - 1e-12 <= angle_rad <= q4.upper + 1e-12:
            raise InputError(
                f"{what} {math.degrees(angle_rad):.6g} deg is outside the q4 joint limits "
                f"[{q4.lower_deg:g}, {q4.upper_deg:g}] deg of {self.label}"
            )

    def with_mass(self, link: str, mass_kg: float) -> Problem:
        """A copy with one link's mass changed (the diagnosis's mass_error effect)."""
        links = self.links.model_copy(
            update={link: getattr(self.links, link).model_copy(update={"mass_kg": mass_kg})}
        )
        return self.model_copy(update={"links": links})


def check_run_length(duration_s: float, rate_hz: float, what: str) -> None:
    """Raise an InputError (ValueError) naming `what` unless a run of `duration_s` [s] sampled at `rate_hz`
    is within MAX_DURATION_S and MAX_ROWS; called before anything is allocated for it."""
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise InputError(f"{what} {duration_s:g} s: not a positive number of seconds")
    if duration_s > MAX_DURATION_S:
        raise InputError(f"{what} {duration_s:g} s: longer than the longest run, {MAX_DURATION_S:g} s")
    if duration_s * rate_hz > MAX_ROWS:
        raise InputError(f"{what} {duration_s:g} s at {rate_hz:g} Hz: {duration_s * rate_hz:.3g} samples, more than "
                         f"the {MAX_ROWS} an output table may hold")


def check_release_time(release_time_s: float | None, duration_s: float) -> None:
    """Raise an InputError unless a given release time [s] lies within the run, from 0 to `duration_s`."""
    if release_time_s is not None and not (math.isfinite(release_time_s) and 0.0 <= release_time_s < duration_s):
        raise InputError(f"release time {release_time_s:g} s: must lie within the run, from 0 s to before its end "
                         f"at {duration_s:g} s")


def _field(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(top level)"


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file; any fault is one InputError naming file and field."""
    path = Path(path)
    check_input(path, "problem file")
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{path}: no such problem file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read: {exc}") from None
    return parse_problem(text, path)


def parse_problem(text: str, path: Path) -> Problem:
    """Validate a problem file's text (read from, or to be written to, `path`); any fault is one
    InputError naming the file and the field."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML: {exc}") from None
    try:
        problem = Problem.model_validate(raw)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = _field(err["loc"])
        msg = err["msg"]
        if err["type"] == "extra_forbidden":
            msg = "unknown key"
        elif err["type"] == "missing":
            msg = "missing value"
        elif "input" in err and err["type"] != "value_error":
            msg = f"{msg} (got {err['input']!r})"
        if msg.startswith("Value error, "):
            msg = msg.removeprefix("Value error, ")
        raise InputError(f"{path}: {where}: {msg}") from None
    return problem.model_copy(update={"path": path})
