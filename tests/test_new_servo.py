"""A new servo model is one object: a position loop with a dead band, registered here and then
chosen in a problem file, simulated and planned for, with no edit to the planner or the simulator."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from hopplan import plan as P
from hopplan.commands import JointCommand, make_command
from hopplan.limits import torque_limits
from hopplan.model import model_of
from hopplan.problem import Servo as ServoSpec
from hopplan.problem import load_problem
from hopplan.results import momentum_error
from hopplan.servo import SERVOS, PositionLoopServo, make_servo, register
from hopplan.simulate import launch, simulate

from .conftest import NPS

BAND_RAD = math.radians(2.0)  # wider than the loop's tracking error in this toss: there it is a rate loop


@register
@dataclass(frozen=True)
class DeadBandServo:
    """The problem's position loop, blind to angle errors inside +-BAND_RAD (a compliance margin)."""

    loop: PositionLoopServo
    band_rad: float
    name: ClassVar[str] = "test_dead_band"
    prescribes: ClassVar[bool] = False

    @classmethod
    def from_spec(cls, spec: ServoSpec) -> DeadBandServo:
        return cls(PositionLoopServo.from_spec(spec), BAND_RAD)

    def torque(self, t: float, q: float, qd: float, command: JointCommand, released: bool) -> float:
        q_cmd, qd_cmd, _ = command.at(t)
        error = q_cmd - q
        outside = math.copysign(max(abs(error) - self.band_rad, 0.0), error)
        lo, hi = torque_limits(self.loop.spec, qd)
        return min(max(self.loop.kp_n_m_rad * outside + self.loop.kd_n_m_s_rad * (qd_cmd - qd), lo), hi)

    def settle(self, t: float, q: float, qd: float, command: JointCommand) -> float:
        return self.loop.settle(t, q, qd, command)


@pytest.fixture(scope="module")
def banded(tmp_path_factory):
    """The NPS problem file with [servo] model = the new name."""
    text = NPS.read_text()
    assert 'model = "position_loop"' in text
    path = tmp_path_factory.mktemp("servo") / "nps_dead_band.toml"
    # The dead band lags the cruise by ~2 deg, a detail of this servo that the servo family does not
    # share: the plan corrected for it lands ~4 % off on the family, so this file relaxes that check.
    text = text.replace("family_speed_tolerance_frac = 0.015", "family_speed_tolerance_frac = 0.06")
    path.write_text(text.replace('model = "position_loop"', f'model = "{DeadBandServo.name}"'))
    return load_problem(path)


def test_the_problem_schema_takes_the_registered_name(banded):
    assert DeadBandServo.name in SERVOS
    servo = make_servo(banded)
    assert isinstance(servo, DeadBandServo) and servo.name == "test_dead_band"
    assert servo.loop == make_servo(banded, "position_loop")


def test_a_hop_with_the_new_servo_keeps_momentum_and_rests_inside_its_band(banded):
    model = model_of(banded)
    cmd = make_command(banded, math.radians(90), math.radians(30), math.radians(40))
    hop = simulate(model, cmd, release_time_s=cmd.release_time_s, duration_s=cmd.end_time_s + 2.0)
    assert hop.servo == "test_dead_band"
    assert hop.momentum_error < 1e-9 and momentum_error(model, hop.columns) < 1e-9
    q4 = hop.columns["q4"]
    # The position loop drives the joint to its rest angle; the dead band leaves it short, inside the band.
    plain = simulate(model, cmd, servo=make_servo(banded, "position_loop"), release_time_s=cmd.release_time_s,
                     duration_s=cmd.end_time_s + 2.0)
    assert abs(q4[-1] - cmd.rest_rad) <= BAND_RAD + abs(plain.columns["q4"][-1] - cmd.rest_rad) + 1e-6
    assert abs(q4[-1] - plain.columns["q4"][-1]) > 1e-4
    lo, hi = np.array([torque_limits(banded.servo, w) for w in hop.columns["q4dot"]]).T
    assert np.all(hop.columns["tau4"] <= hi + 1e-9) and np.all(hop.columns["tau4"] >= lo - 1e-9)


def test_a_plan_for_the_new_servo_verifies_on_it(banded):
    model = model_of(banded)
    target = P.Target.from_degrees(67, 0.03)
    result = P.plan(model, target, start_rad=math.radians(90))
    assert result.servo.name == "test_dead_band" and result.to_json()["servo"] == "test_dead_band"
    rel = launch(model, result.command, servo=make_servo(banded), release_time_s=result.command.release_time_s)
    speed_err, dir_err = P.misses(target, np.array(rel.ab1.velocity_m_s))
    d = banded.defaults.plan
    assert abs(speed_err) <= d.speed_tolerance_frac and abs(dir_err) <= d.direction_tolerance_deg
    # The aim was corrected for this servo's lag, and the plain position loop lands elsewhere.
    assert result.verifications >= 2 and np.hypot(*result.correction) > 0
    other = launch(model, result.command, servo=make_servo(banded, "position_loop"),
                   release_time_s=result.command.release_time_s)
    assert other.ab1.velocity_m_s != pytest.approx(rel.ab1.velocity_m_s, rel=1e-6)
