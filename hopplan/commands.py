"""Jerk-limited setpoints for the proximal-joint servo, made with Ruckig.

A command has two offline Ruckig segments (the community edition has no
intermediate waypoints): the toss, from the start angle at rest to the release
angle at the release rate, and the brake, from there to rest. The gripper is
commanded open at the end of the toss. The limits and rate come from the
problem file's [command] table. The gripper is commanded open `[gripper] latency_s` before
the toss ends, so that the vehicles separate at the release the toss was made for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from hopplan.errors import InputError
from hopplan.io.output import atomic_path
from hopplan.problem import Problem

COLUMNS = ("t", "q4_cmd", "q4dot_cmd", "q4ddot_cmd", "gripper_open")


@dataclass(frozen=True, eq=False)
class JointCommand:
    """The q4 setpoint: `toss` then `brake`, held at rest after; `at(t)` gives (q, qd, qdd)."""

    toss: Trajectory
    brake: Trajectory
    start_rad: float
    release_rad: float
    release_rate_rad_s: float  # signed: toward the release angle
    latency_s: float = 0.0  # [gripper] latency_s: the open command leads the release by this
    lead_s: float = 0.0  # rest at the start angle before the toss begins [s]

    @property
    def release_time_s(self) -> float:
        """When the toss segment ends: the release (separation) the command is made for [s]."""
        return self.lead_s + self.toss.duration

    @property
    def gripper_open_s(self) -> float:
        """When the gripper is commanded open [s]: `latency_s` before the release."""
        return self.release_time_s - self.latency_s

    @property
    def end_time_s(self) -> float:
        """When the brake has stopped the joint [s]."""
        return self.release_time_s + self.brake.duration

    @property
    def rest_rad(self) -> float:
        """Where the brake stops q4 [rad]."""
        return self.brake.at_time(self.brake.duration)[0][0]

    @property
    def direction(self) -> float:
        """+1 if the toss increases q4, -1 if it decreases it."""
        return 1.0 if self.release_rad >= self.start_rad else -1.0

    def at(self, t: float) -> tuple[float, float, float]:
        """Setpoint angle [rad], rate [rad/s] and acceleration [rad/s^2] at time t [s]."""
        t -= self.lead_s
        if t <= 0.0:
            return self.start_rad, 0.0, 0.0
        if t <= self.toss.duration:
            p, v, a = self.toss.at_time(t)
        elif t <= self.toss.duration + self.brake.duration:
            p, v, a = self.brake.at_time(t - self.toss.duration)
        else:
            return self.rest_rad, 0.0, 0.0
        return p[0], v[0], a[0]

    def sample(self, rate_hz: float, duration_s: float | None = None) -> dict[str, np.ndarray]:
        """The command at `rate_hz` from 0 until the brake has ended (or to `duration_s`)."""
        end = self.end_time_s if duration_s is None else duration_s
        t = np.arange(math.ceil(end * rate_hz - 1e-9) + 1) / rate_hz  # the last row at or past `end`
        q, qd, qdd = np.array([self.at(ti) for ti in t]).T
        gripper = (t >= self.gripper_open_s - 1e-12).astype(int)
        return {"t": t, "q4_cmd": q, "q4dot_cmd": qd, "q4ddot_cmd": qdd, "gripper_open": gripper}


def _limits(problem: Problem, inp: InputParameter) -> None:
    c = problem.command
    inp.max_velocity = [c.max_velocity_rad_s]
    inp.max_acceleration = [c.max_acceleration_rad_s2]
    inp.max_jerk = [c.max_jerk_rad_s3]


def _calculate(inp: InputParameter, what: str) -> Trajectory:
    trajectory = Trajectory(1)
    result = Ruckig(1).calculate(inp, trajectory)
    if result not in (Result.Working, Result.Finished):
        raise InputError(f"the {what} command cannot be made within the [command] limits ({result.name})")
    return trajectory


def make_command(
    problem: Problem,
    start_rad: float,
    release_rad: float,
    release_rate_rad_s: float,
    *,
    toss_time_s: float | None = None,
    open_on_grid: bool = False,
) -> JointCommand:
    """Command from (start, at rest) to (release, |rate| toward it), then brake to rest.

    The toss never runs faster than the release rate: it accelerates to it and holds it.
    `toss_time_s`, where given, stretches the toss segment to that duration (Ruckig's
    minimum duration). The brake must stop inside the q4 joint limits. With `open_on_grid`
    (a plan's command) the toss starts after a rest of less than one `[command] rate_hz`
    period, so that the gripper's open command falls on a sample of commands.csv: the
    servo's interface opens the gripper at a sample, and a sample late would part the
    vehicles in the brake (NPS: 0.3 % of speed, flown in MuJoCo). The rest changes nothing
    in the launch; it only moves the clock.
    """
    problem.check_q4(start_rad, "start angle")
    problem.check_q4(release_rad, "release angle")
    if math.isclose(start_rad, release_rad, abs_tol=1e-9):
        raise InputError("start and release angle are the same: there is no toss")
    rate_limit = problem.command.max_velocity_rad_s
    if not 0.0 < abs(release_rate_rad_s) <= rate_limit + 1e-12:
        raise InputError(
            f"release rate {math.degrees(abs(release_rate_rad_s)):.4g} deg/s must be above 0 and at "
            f"most the command limit {math.degrees(rate_limit):.4g} deg/s ([command] max_velocity_rad_s)"
        )
    direction = 1.0 if release_rad > start_rad else -1.0
    rate = direction * abs(release_rate_rad_s)

    inp = InputParameter(1)
    _limits(problem, inp)
    inp.max_velocity = [abs(rate)]  # accelerate to the release rate and hold it: no overshoot
    inp.current_position, inp.current_velocity, inp.current_acceleration = [start_rad], [0.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [release_rad], [rate], [0.0]
    if toss_time_s is not None:
        inp.minimum_duration = toss_time_s
    toss = _calculate(inp, "toss")

    brake_in = InputParameter(1)
    _limits(problem, brake_in)
    brake_in.control_interface = ControlInterface.Velocity
    brake_in.current_position, brake_in.current_velocity = [release_rad], [rate]
    brake_in.current_acceleration = [0.0]
    brake_in.target_velocity, brake_in.target_acceleration = [0.0], [0.0]
    brake = _calculate(brake_in, "brake")

    latency = problem.gripper.latency_s
    if latency >= toss.duration:
        raise InputError(f"[gripper] latency_s = {latency:g} s is not shorter than the toss "
                         f"({toss.duration:.4g} s): the gripper cannot be commanded open before the toss starts")
    lead = 0.0
    if open_on_grid:
        hz = problem.command.rate_hz
        lead = math.ceil((toss.duration - latency) * hz - 1e-9) / hz - (toss.duration - latency)
    command = JointCommand(toss, brake, start_rad, release_rad, rate, latency, lead)
    lo, hi = problem.joints.q4.lower, problem.joints.q4.upper
    if not lo - 1e-9 <= command.rest_rad <= hi + 1e-9:
        raise InputError(
            f"braking after release at {math.degrees(abs(rate)):.4g} deg/s stops at "
            f"{math.degrees(command.rest_rad):.4g} deg, past the q4 joint limits "
            f"[{problem.joints.q4.lower_deg:g}, {problem.joints.q4.upper_deg:g}] deg"
        )
    return command


def default_command(
    problem: Problem,
    start_rad: float | None = None,
    release_rad: float | None = None,
    release_rate_rad_s: float | None = None,
) -> JointCommand:
    """The problem's nominal command ([defaults.simulate]), with any of its three values given instead."""
    d = problem.defaults.simulate
    return make_command(
        problem,
        math.radians(d.start_angle_deg) if start_rad is None else start_rad,
        math.radians(d.release_angle_deg) if release_rad is None else release_rad,
        math.radians(d.release_rate_deg_s) if release_rate_rad_s is None else release_rate_rad_s,
    )


def write_commands_csv(command: JointCommand, path: Path, rate_hz: float) -> None:
    """Write `commands.csv`: t, q4_cmd, q4dot_cmd, q4ddot_cmd, gripper_open (first 1 = the open
    command, [gripper] latency_s before the release)."""
    s = command.sample(rate_hz)
    data = np.column_stack([s[c] for c in COLUMNS])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, data, delimiter=",", header=",".join(COLUMNS), comments="",
                   fmt=["%.4f", "%.9f", "%.9f", "%.9f", "%d"])


@dataclass(frozen=True, eq=False)
class SampledCommand:
    """A commands.csv as a servo reads it: the setpoint (angle, rate, acceleration) interpolated
    linearly between its rows, held at the last row after; the first gripper_open = 1 row is the
    open command."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    gripper_open_s: float

    @property
    def start_rad(self) -> float:
        """The first setpoint [rad]: where the stack rests before the toss."""
        return float(self.q[0])

    @property
    def direction(self) -> float:
        """+1 if the toss increases q4, -1 if it decreases it (toward the open command's angle)."""
        return 1.0 if self.at(self.gripper_open_s)[0] >= self.start_rad else -1.0

    def at(self, t: float) -> tuple[float, float, float]:
        """Setpoint angle [rad], rate [rad/s] and acceleration [rad/s^2] at time t [s]."""
        return (float(np.interp(t, self.t, self.q)), float(np.interp(t, self.t, self.qd)),
                float(np.interp(t, self.t, self.qdd)))


def read_commands_csv(path: Path) -> SampledCommand:
    """Read a commands.csv (`write_commands_csv`'s columns); a file that is not one is an
    InputError naming the file and what is wrong."""
    try:
        data = np.genfromtxt(path, delimiter=",", names=True, dtype=float)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot be read as commands.csv ({exc})") from None
    if data.dtype.names != COLUMNS or data.size < 2:
        raise InputError(f"{path}: a commands.csv has the columns {','.join(COLUMNS)} and at least two rows")
    cols = {c: np.atleast_1d(data[c]) for c in COLUMNS}
    bad = np.flatnonzero(~np.all(np.isfinite(np.column_stack(list(cols.values()))), axis=1))
    if bad.size:
        raise InputError(f"{path}: line {bad[0] + 2} has a value that is not a number")
    if np.any(np.diff(cols["t"]) <= 0):
        raise InputError(f"{path}: column t must increase from row to row")
    opened = np.flatnonzero(cols["gripper_open"] == 1)
    if opened.size == 0:
        raise InputError(f"{path}: no row opens the gripper (gripper_open = 1)")
    return SampledCommand(cols["t"], cols["q4_cmd"], cols["q4dot_cmd"], cols["q4ddot_cmd"],
                          float(cols["t"][opened[0]]))
