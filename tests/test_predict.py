"""The fast predictor (hopplan.predict) against the reference simulator (hopplan.simulate)."""

from __future__ import annotations

import numpy as np
import pytest

from hopplan import predict
from hopplan.commands import default_command
from hopplan.io.recording import POSE_COLUMNS
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.scenario import Physics, Stack
from hopplan.servo import make_servo
from hopplan.simulate import simulate
from tests.conftest import NPS as PROBLEM


class _CommandProfile:
    def __init__(self, command) -> None:
        self.command = command

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = np.array([self.command.at(x) for x in np.atleast_1d(t)])
        return a[:, 0], a[:, 1]


def test_fast_predictor_matches_the_simulator() -> None:
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    phys = Physics(accel_m_s2=(0.002, -0.001), drag_per_s=0.05, release_impulse_n_s=(0.01, -0.02),
                   release_delay_s=0.05)
    t = np.arange(0.0, 5.0, 0.01)
    ref = simulate(HopModel(p), cmd, servo=make_servo(p, "ideal"), stack=stack, physics=phys,
                   release_time_s=cmd.release_time_s, times=t).columns
    fast = predict.predict(HopModel(p), stack, _CommandProfile(cmd), t, cmd.release_time_s, phys)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < 1e-5, c


def test_compliant_predictor_matches_the_simulator() -> None:
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    phys = Physics(accel_m_s2=(0.002, -0.001), release_impulse_n_s=(0.01, -0.02), q6_spring=(8.0, 0.1))
    t = np.arange(0.0, 5.0, 0.01)
    ref = simulate(HopModel(p), cmd, servo=make_servo(p, "ideal"), stack=stack, physics=phys,
                   release_time_s=cmd.release_time_s, times=t).columns
    assert np.ptp(ref["q6"]) > 0.05  # it rings
    profile = _CommandProfile(cmd)
    profile.at = cmd.at
    fast = predict.predict(HopModel(p), stack, profile, t, cmd.release_time_s, phys)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < (1e-4 if c.endswith("theta") else 1e-5), c


def test_a_compliant_grasp_is_refused_not_ignored() -> None:
    """Physics.grasp_spring is not modelled by the predictor: it says so instead of predicting a rigid grasp."""
    p = load_problem(PROBLEM)
    cmd = default_command(p)
    with pytest.raises(ValueError, match="grasp_spring"):
        predict.predict(HopModel(p), Stack.nominal(HopModel(p), cmd.start_rad), _CommandProfile(cmd),
                        np.arange(0.0, 2.0, 0.01), cmd.release_time_s, Physics(grasp_spring=(300.0, 1.0)))
