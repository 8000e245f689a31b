"""Synthetic recordings: the simulator with concealed effects, measured like a testbed.

The hop is flown with the reference simulator (the problem's servo on the nominal
command, or a slowed servo) with the effects' physics; the gripper is commanded
open at the end of the command's toss segment. Before the toss the stack rests
for a rest segment: still at the recording's first sample, then carried by a field
where the effects have one (a tilted table acts from the start, as in the MuJoCo
engine). Then it is measured: motion capture with Gaussian noise
(0.5 mm on positions, 0.003 rad on headings), the encoder quantised at the
problem's resolution (0.088 deg), all on a 100 Hz clock. The header says only
what a testbed would: problem, commanded angles, the commanded release time.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from hopplan.commands import JointCommand, default_command
from hopplan.diagnose import simulators
from hopplan.diagnose.effects import Effect, Scenario, SlowdownProfile, scenario_of
from hopplan.errors import InputError
from hopplan.model import HopModel
from hopplan.problem import Problem, check_run_length
from hopplan.scenario import Stack

MOCAP_POSITION_NOISE_M = 0.5e-3
MOCAP_ANGLE_NOISE_RAD = 0.003
RATE_HZ = 100.0
REST_S = 1.0
POSITIONS = ("ab1_x", "ab1_y", "ab2_x", "ab2_y")
HEADINGS = ("ab1_theta", "ab2_theta")


def min_duration_s(release_time_s: float) -> float:
    """The shortest run after the rest [s, whole ms] with a sample past the release command at `release_time_s`."""
    return math.ceil((release_time_s + 1.0 / RATE_HZ) * 1e3 - 1e-6) / 1e3


def check_duration(duration_s: float, release_time_s: float, rest_s: float = REST_S) -> None:
    """An InputError unless a run of `duration_s` [s] after the rest reaches past the release command."""
    if not math.isfinite(duration_s):
        raise InputError(f"duration {duration_s:g}: not a finite number of seconds")
    need = min_duration_s(release_time_s)
    if duration_s < need:
        raise InputError(f"duration {duration_s:g} s: the recording would end before the release (the release "
                         f"command comes {release_time_s:.3f} s after the {rest_s:g} s rest, release_time "
                         f"{rest_s + release_time_s:.3f} s); give a duration of at least {need:.3f} s")
    check_run_length(rest_s + duration_s, RATE_HZ, "duration")


def synthesize(
    model: HopModel,
    effects: list[tuple[Effect, dict[str, float]]],
    seed: int,
    *,
    duration_s: float | None = None,
    rest_s: float = REST_S,
    position_noise_m: float = MOCAP_POSITION_NOISE_M,
    angle_noise_rad: float = MOCAP_ANGLE_NOISE_RAD,
) -> tuple[dict[str, np.ndarray], dict[str, object]]:
    """Recording columns (t, poses, q4, q4_cmd) and metadata of one synthetic run.

    `duration_s` (default: the problem's [defaults.simulate]) is the run after the rest
    segment; it must reach a sample past the release command (InputError otherwise).
    """
    if seed < 0:
        raise InputError(f"--seed {seed}: the seed of the noise must be 0 or above")
    problem = model.problem
    command = default_command(problem)
    if duration_s is None:
        duration_s = problem.defaults.simulate.duration_s
    check_duration(duration_s, command.gripper_open_s, rest_s)
    scenario = scenario_of(effects)
    dt = 1.0 / RATE_HZ
    t_toss = np.arange(0.0, duration_s + 0.5 * dt, dt)
    # The joint columns are read joint_delay_s late: the joint value at t is the truth at t - delay.
    t_joint = t_toss - scenario.joint_delay_s
    n_rest = round(rest_s * RATE_HZ)
    t = np.concatenate([np.arange(n_rest) * dt, rest_s + t_toss])
    toss = t - rest_s  # the toss clock (the rest before 0)
    truth = _fly(model, command, scenario, rest_s, duration_s, np.concatenate([toss, t_joint]))
    joint = np.concatenate([np.full(n_rest, -1.0), t_joint])
    cols = _measure(truth, t, toss, joint, np.random.default_rng(seed), position_noise_m, angle_noise_rad,
                    math.radians(problem.servo.encoder_resolution_deg))
    cols["q4_cmd"] = np.array([command.at(x)[0] for x in joint])
    return cols, _header(problem, rest_s + command.gripper_open_s, seed)


Truth = Callable[[str, np.ndarray], np.ndarray]  # column, toss-clock times -> the simulated values


def _fly(model: HopModel, command: JointCommand, scenario: Scenario, rest_s: float, duration_s: float,
         needed: np.ndarray) -> Truth:
    """The hop flown with the scenario (the problem's servo on the command, or a slowed servo)
    after the stack's rest of `rest_s`, as a function of the column and the toss-clock times
    (held at the ends)."""
    profile = None
    if scenario.slowdown is not None:
        grid = np.arange(0.0, duration_s + 1.0, 0.001)
        cq, cqd, _ = np.array([command.at(x) for x in grid]).T
        profile = SlowdownProfile(scenario.slowdown, command.release_rad, grid, cq, cqd)
    times = np.unique(np.clip(needed, -rest_s, duration_s))
    flown = scenario.model(model)
    stack = dataclasses.replace(Stack.nominal(flown, command.start_rad), rest_s=rest_s)
    hop = simulators.fly(flown, command, profile=profile, physics=scenario.physics, stack=stack,
                         release_time_s=command.gripper_open_s, times=times)
    c = hop.columns

    def at(name: str, tt: np.ndarray) -> np.ndarray:
        return np.interp(np.clip(tt, -rest_s, duration_s), c["t"], c[name])

    return at


def _measure(truth: Truth, t: np.ndarray, toss: np.ndarray, joint: np.ndarray, rng: np.random.Generator,
             position_noise_m: float, angle_noise_rad: float, encoder_rad: float) -> dict[str, np.ndarray]:
    """The testbed's measurement at recording times t: mocap with Gaussian noise (poses at the
    toss-clock times `toss`), the encoder quantised (q4 at the joint clock's times `joint`)."""
    cols: dict[str, np.ndarray] = {"t": t}
    for name in POSITIONS:
        cols[name] = truth(name, toss) + rng.normal(0.0, position_noise_m, t.size)
    for name in HEADINGS:
        cols[name] = truth(name, toss) + rng.normal(0.0, angle_noise_rad, t.size)
    cols["q4"] = np.round(truth("q4", joint) / encoder_rad) * encoder_rad
    return cols


def _header(problem: Problem, release_time_s: float, seed: int) -> dict[str, object]:
    """What a testbed's header would say: problem, commanded angles, the commanded release time."""
    d = problem.defaults.simulate
    return {
        "problem": problem.name,
        "start_angle_deg": f"{d.start_angle_deg:g}",
        "release_angle_deg": f"{d.release_angle_deg:g}",
        "release_time": f"{release_time_s:.3f}",
        "source": f"hopplan synth (seed {seed})",
    }
