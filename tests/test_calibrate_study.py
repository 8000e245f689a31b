"""The calibrate study's machinery (hopplan.engines.calibrate_study): plans flown from their commands.csv
in the MuJoCo engine with concealed physics. The problem with that physics written in plans a hop that
hits where the nominal one misses; a plan to a place passes its point in MuJoCo too."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hopplan.model import model_of
from hopplan.plan import Target, plan
from hopplan.plan.place import TOLERANCE_M, Place, plan_to
from hopplan.plan.target import misses
from hopplan.problem import load_problem

from .conftest import NPS

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install 'hopplan[validation]')")

from hopplan.engines import calibrate_study as study  # noqa: E402
from hopplan.engines.mujoco import parse_effect, world_of  # noqa: E402

TARGET = Target.from_degrees(-127.5, 0.045)


@pytest.fixture(scope="module")
def model():
    return model_of(load_problem(NPS))


def test_the_truth_written_in_hits_where_the_nominal_plan_misses(model, tmp_path):
    """Issue 11's testbed (60 ms release delay, AB2 11.5 kg, a stiffer servo): the nominal plan misses
    by more than 5 % in MuJoCo; the plan for the problem with that physics written in hits to 1 %."""
    world = world_of([parse_effect(s, model) for s in dict(study.SCENARIOS)["issue_11"]])
    p = plan(model, TARGET, start_rad=math.radians(90))
    f = study.fly_file(model, p.command, world, tmp_path, p.command.release_time_s + 0.3)
    assert misses(TARGET, np.array(f.ab1.velocity_m_s))[0] < -0.05
    truth = study.truth_problem(model.problem, study.truth_of(world))
    assert truth.gripper.latency_s == 0.06 and truth.links.L4.mass_kg == 11.5
    assert truth.links.L4.inertia_kg_m2 == model.problem.links.L4.inertia_kg_m2  # as the engine keeps it
    assert (truth.servo.position_loop.kp_n_m_rad, truth.servo.position_loop.kd_n_m_s_rad) == (300.0, 14.0)
    q = plan(model_of(truth), TARGET, start_rad=math.radians(90))
    g = study.fly_file(model, q.command, world, tmp_path, q.command.release_time_s + 0.3)  # the testbed flies it
    assert g.separation_time_s - g.release_time_s == pytest.approx(0.06, abs=1e-9)  # the concealed delay only
    speed, direction = misses(TARGET, np.array(g.ab1.velocity_m_s))
    assert abs(speed) < 0.01 and abs(direction) < 0.3


def test_a_place_is_passed_in_mujoco(model, tmp_path):
    """A plan to a point 0.6 m away, flown from its commands.csv in MuJoCo: AB1's CoM there (the
    engine's subtree CoM) passes within the tolerance, when the planner said."""
    pp = plan_to(model, Place(-0.35, -0.5), start_rad=math.radians(90))
    f = study.fly_file(model, pp.plan.command, world_of([]), tmp_path, pp.passed.time_s + 1.0)
    miss, when = study.closest_in(f, np.array([-0.35, -0.5]))
    assert miss < TOLERANCE_M
    assert when == pytest.approx(pp.passed.time_s, abs=0.2)
    np.testing.assert_allclose(f.com("L1", np.array([f.separation_time_s]))[0], pp.release.ab1_com_m, atol=1e-4)


def test_a_refusal_is_a_short_reason_and_out_of_reach_targets_are_counted_apart(model):
    """An exit cell says the exit code and the closest reachable launch, without the problem's path
    and uncut; a target the true testbed cannot reach either is no miss of the calibration: the
    headline counts it apart."""
    from hopplan.errors import UnreachableError

    with pytest.raises(UnreachableError) as caught:
        plan(model, Target.from_degrees(-127.5, 0.5), start_rad=math.radians(90))
    reason = study.refusal(caught.value)
    assert reason.startswith("closest reachable ") and "m/s toward" in reason and str(NPS) not in reason

    def row(variant, target, **kw):
        return {"scenario": "s", "variant": variant, "target": target, **kw}

    far = {"exit": 3, "error": reason}
    rows = [row("nominal", "a", speed_err=0.1, dir_err_deg=0.0), row("truth", "a", speed_err=0.0, dir_err_deg=0.0),
            row("calibrated", "a", speed_err=0.001, dir_err_deg=0.1),
            row("nominal", "b", speed_err=0.3, dir_err_deg=2), row("calibrated", "b", **far), row("truth", "b", **far)]
    lines = study.summary([{"scenario": "s", "specs": ("release_delay=dt:0.06",), "rows": rows, "places": [],
                            "values": {}}], "regenerate")
    head = next(x for x in lines if x.startswith("- launch velocity plans"))
    assert "of the 1 that the true testbed can reach: calibrated 1, nominal 0, truth 1. 1 more" in head, head
    assert "refused there too for 1" in head, head
    assert any(f"| exit 3: {reason} |" in x for x in lines)
