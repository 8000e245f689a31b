"""A new effect is one object: anisotropic drag, defined here, synthesized and named by the diagnosis.

Nothing in hopplan.diagnose knows this effect: it is one `Effect` (its parameters, its scenario
change, its start, its study draw), passed to `diagnose` in a library of one's own. Its physics
is one `Physics` field (`drag_xy_per_s`), read where both simulators take a CoM's acceleration.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from hopplan.commands import default_command
from hopplan.diagnose import LIBRARY, Effect, Param, Scenario, diagnose
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import POSE_COLUMNS, read_recording, write_recording
from hopplan.model import HopModel
from hopplan.predict import predict
from hopplan.problem import load_problem
from hopplan.scenario import Physics, Stack
from hopplan.servo import make_servo
from hopplan.simulate import simulate

from .conftest import CommandProfile

PROBLEM = Path(__file__).resolve().parent.parent / "problems" / "nps_fss_s3.toml"


def _anisotropic(s: Scenario, p: dict[str, float]) -> Scenario:
    return dataclasses.replace(s, physics=dataclasses.replace(s.physics, drag_xy_per_s=(p["cx"], p["cy"])))


ANISOTROPIC_DRAG = Effect(
    "anisotropic_drag", "a linear viscous force with its own coefficient along the table's x and y",
    (Param("cx", "1/s", 0.0, 2.0, 0.02, meaning="drag per unit mass and speed along the table's x"),
     Param("cy", "1/s", 0.0, 2.0, 0.02, meaning="drag per unit mass and speed along the table's y")),
    _anisotropic, (0.02, 0.02),
    lambda rng, e: {"cx": rng.uniform(0.06, 0.1), "cy": rng.uniform(0.0, 0.01)})


def test_both_simulators_have_the_new_physics() -> None:
    """The fast predictor agrees with the reference simulator under anisotropic drag, and the
    drag along x slows the system's x motion only (on each vehicle it also turns the stack)."""
    model = HopModel(load_problem(PROBLEM))
    cmd = default_command(model.problem)
    stack = Stack(0.1, -0.2, 0.3, cmd.start_rad, 0.02, -0.03)
    phys = Physics(drag_xy_per_s=(0.08, 0.0))
    t = np.arange(0.0, 5.0, 0.01)
    ref = simulate(model, cmd, servo=make_servo(model.problem, "ideal"), stack=stack, physics=phys,
                   release_time_s=cmd.release_time_s, times=t).columns
    fast = predict(model, stack, CommandProfile(cmd), t, cmd.release_time_s, phys)
    for c in POSE_COLUMNS:
        assert np.max(np.abs(fast[c] - ref[c])) < 1e-5, c
    free = simulate(model, cmd, servo=make_servo(model.problem, "ideal"), stack=stack,
                    release_time_s=cmd.release_time_s, times=t).columns
    assert abs(ref["ab1_x"][-1] - free["ab1_x"][-1]) > 1e-3  # x slowed
    assert abs(ref["com_y"][-1] - free["com_y"][-1]) < 1e-7  # the system's y untouched
    assert abs(ref["ab1_theta"][-1] - free["ab1_theta"][-1]) > 1e-4  # each vehicle's drag: a couple in the toss


def test_a_new_effect_is_synthesized_and_named(tmp_path: Path) -> None:
    model = HopModel(load_problem(PROBLEM))
    values = ANISOTROPIC_DRAG.sample(np.random.default_rng(3))
    cols, meta = synthesize(model, [(ANISOTROPIC_DRAG, values)], 8, duration_s=8.0)
    path = tmp_path / "aniso.csv"
    write_recording(path, cols, meta)
    d = diagnose(read_recording(path), model, (*LIBRARY, ANISOTROPIC_DRAG))
    assert d.named == ("anisotropic_drag",), d.verdict
    for name, true in values.items():
        lo, hi = d.chosen.ci95["anisotropic_drag"][name]
        assert lo <= true <= hi, (name, true, lo, hi)
    assert d.to_json()["effects"][0]["units"] == {"cx": "1/s", "cy": "1/s"}
