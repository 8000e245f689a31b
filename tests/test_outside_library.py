"""Physics outside the diagnosis's library, made by the independent MuJoCo engine: a table that is
a shallow bowl, stiction at low speed, a tracked frame offset from the body's CoM. The engine makes
each as physics (checked here), and `hopplan diagnose`, run as a user would, calls each an
unexplained mismatch in the right place, never a library effect."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import NPS, refused, run

mujoco = pytest.importorskip("mujoco", reason="MuJoCo is not installed (pip install 'hopplan[validation]')")

from hopplan.commands import default_command  # noqa: E402
from hopplan.engines import mujoco as engine  # noqa: E402
from hopplan.io.mjcf import GRAVITY_M_S2  # noqa: E402
from hopplan.model import HopModel  # noqa: E402
from hopplan.problem import load_problem  # noqa: E402

MEASURE = "rate_hz:62.5,jitter_ms:1,drop:0.02,position_mm:1,angle_rad:0.005"


@pytest.fixture(scope="module")
def nps_model() -> tuple[HopModel, object]:
    model = HopModel(load_problem(NPS))
    return model, default_command(model.problem)


def _world(model: HopModel, *specs: str) -> engine.World:
    return engine.world_of([engine.parse_effect(s, model) for s in specs])


def _coms(flight: engine.Flight, k: int) -> dict[str, np.ndarray]:
    """The system's and each vehicle tree's CoM position and velocity (x, y) at step k."""
    m, d = flight.mj_model, mujoco.MjData(flight.mj_model)
    d.qpos[:], d.qvel[:] = flight.qpos[k], flight.qvel[k]
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    return {b: np.concatenate([d.subtree_com[m.body(b).id][:2], d.subtree_linvel[m.body(b).id][:2]])
            for b in ("world", "L1", "L4")}


def test_bowl_pulls_each_vehicle_toward_its_centre(nps_model) -> None:
    """Centred on the stack's CoM at rest, the bowl leaves the system CoM where it is and pulls the
    separation back by g / R times itself (the spring a bowl is), from the start."""
    model, command = nps_model
    radius = 500.0
    bowl = engine.fly(model, command, _world(model, f"bowl=radius_m:{radius}"), duration_s=4.0)
    flat = engine.fly(model, command, duration_s=4.0)
    k = len(bowl.t) - 1
    b, f = _coms(bowl, k), _coms(flat, k)
    np.testing.assert_allclose(b["world"][:2], f["world"][:2], atol=1e-9)
    (a, t0), (mid, _), (c, t1) = ((_coms(bowl, j)["L1"] - _coms(bowl, j)["L4"], bowl.t[j])
                                  for j in (k - 400, k - 200, k))
    accel = (c[2:] - a[2:]) / (t1 - t0)  # the separation's acceleration over the last 0.1 s
    np.testing.assert_allclose(accel, -GRAVITY_M_S2 / radius * mid[:2], rtol=1e-3)
    assert np.linalg.norm(b["L1"][:2] - f["L1"][:2]) > 1e-3  # the pull shows (by 4 s: millimetres)


def test_stiction_stops_and_holds_a_slow_vehicle(nps_model) -> None:
    """Both vehicles launch at 37 mm/s; pads that grip below 45 mm/s with up to 0.02 m/s^2 stop them
    within about 2 s and hold them: the CoM speed falls at the Coulomb rate, then stays near zero."""
    model, command = nps_model
    held = engine.fly(model, command, _world(model, "stiction=speed_m_s:0.045,accel_m_s2:0.02"), duration_s=5.0)
    launch = math.hypot(*held.ab1.velocity_m_s)
    after = int(np.flatnonzero(held.t > held.separation_time_s + 0.5)[0])
    v = np.hypot(*_coms(held, after)["L1"][2:])
    assert v == pytest.approx(launch - 0.02 * (held.t[after] - held.separation_time_s), abs=3e-3)
    end = _coms(held, len(held.t) - 1)
    for body in ("L1", "L4"):
        assert np.hypot(*end[body][2:]) < 1e-4, body


def test_frame_offset_moves_the_recorded_position_with_the_body(nps_model, tmp_path: Path) -> None:
    """A tracked frame 20 mm along AB1's body x axis: ab1_x, ab1_y are the CoM's plus that offset
    turned by ab1_theta; AB2's columns and the angles are as without it."""
    model, _ = nps_model
    exact = engine.Measurement(position_noise_m=0.0, angle_noise_rad=0.0)
    plain = engine.synthesize(model, [], 1, duration_s=3.0, measurement=exact)[0]
    moved = engine.synthesize(model, [engine.parse_effect("frame_offset=vehicle:AB1,dx_m:0.02", model)], 1,
                              duration_s=3.0, measurement=exact)[0]
    th = plain["ab1_theta"]
    np.testing.assert_allclose(moved["ab1_x"] - plain["ab1_x"], 0.02 * np.cos(th), atol=1e-12)
    np.testing.assert_allclose(moved["ab1_y"] - plain["ab1_y"], 0.02 * np.sin(th), atol=1e-12)
    for name in ("ab1_theta", "ab2_x", "ab2_y", "ab2_theta", "q4"):
        np.testing.assert_array_equal(moved[name], plain[name])


@pytest.mark.parametrize(("spec", "words"), [
    ("bowl=radius_m:0.5", "1 < radius_m"),
    ("bowl=cx_m:1", "give bowl=radius_m:RADIUS"),
    ("stiction=speed_m_s:0.04", "accel_m_s2:ACCEL"),
    ("stiction=speed_m_s:fast,accel_m_s2:0.01", "is not a number"),
    ("frame_offset=dx_m:0.01", "vehicle:AB1|AB2"),
    ("frame_offset=vehicle:AB3,dx_m:0.01", "vehicle:AB1|AB2"),
])
def test_outside_library_bad_specs_exit_2(tmp_path: Path, spec: str, words: str) -> None:
    out = tmp_path / "x.csv"
    refused(run("synth", NPS, "--engine", "mujoco", "--effect", spec, "--out", out, "--duration", "3"), words)
    assert not out.exists()


def _diagnose(folder: Path, spec: str, seed: int) -> tuple[dict, str]:
    """`hopplan synth --engine mujoco` (7 s after the rest, a testbed's artefacts) then `hopplan
    diagnose --json`, as a user would: the JSON and the report."""
    rec, js = folder / "rec.csv", folder / "d.json"
    r = run("synth", NPS, "--engine", "mujoco", "--seed", seed, "--out", rec, "--duration", "7",
            "--measure", MEASURE, "--effect", spec)
    assert r.exit_code == 0, r.output
    r = run("diagnose", rec, "--out", folder / "o", "--json", js)
    assert r.exit_code == 0, r.output  # a diagnosis was made: its verdict says what it found
    return json.loads(js.read_text()), r.output


def _unexplained(d: dict, report: str) -> dict:
    """The verdict is an unexplained mismatch, nothing is named, and the report and JSON say where."""
    assert d["verdict_kind"] == "unexplained", d["verdict"]
    assert d["effects"] == [], d["verdict"]
    assert d["verdict"].startswith("Unexplained mismatch"), d["verdict"]
    assert "verdict: Unexplained mismatch" in report and "unexplained mismatch:" in report
    a = d["assessment"]
    assert not a["noise_test"]["nominal"]["consistent"]
    assert a["candidates"] and all(c["delta_bic"] < 0 for c in a["candidates"])  # the best are listed, not named
    return a["where"]


def test_a_bowl_is_an_unexplained_mismatch_in_the_coast(tmp_path: Path) -> None:
    """A bowl of 1 km radius pulls the vehicles back as they fly apart: in the coast, both bodies."""
    where = _unexplained(*_diagnose(tmp_path, "bowl=radius_m:1000", seed=41))
    assert where["phases"][0] == "coast" and where["t_start"] > 2.6  # after the release at 2.62 s
    assert set(where["bodies"]) == {"AB1", "AB2"}
    assert {"ab1_x", "ab1_y", "ab2_x", "ab2_y"} <= set(where["channels"])
    assert "growing drift" in where["shapes"].values()


def test_stiction_is_an_unexplained_mismatch_in_the_coast(tmp_path: Path) -> None:
    """Pads that grip below 45 mm/s stop both vehicles in the coast: both bodies, growing drifts."""
    where = _unexplained(*_diagnose(tmp_path, "stiction=speed_m_s:0.045,accel_m_s2:0.01", seed=42))
    assert where["phases"] == ["coast"]
    assert set(where["bodies"]) == {"AB1", "AB2"}
    assert all(where["shapes"][c] == "growing drift" for c in ("ab1_x", "ab1_y", "ab2_x", "ab2_y"))


def test_a_frame_offset_is_an_unexplained_mismatch_on_its_body(tmp_path: Path) -> None:
    """AB1's tracked frame 10 mm along its body's x axis off its CoM: the misfit is mostly AB1's (an
    offset across the grasp also moves the stack's pose at rest, which shares it with AB2), its
    position channels first."""
    where = _unexplained(*_diagnose(tmp_path, "frame_offset=vehicle:AB1,dx_m:0.01", seed=43))
    assert where["bodies"][0] == "AB1" and where["body_share"]["AB1"] > 0.6
    assert set(where["channels"][:2]) == {"ab1_x", "ab1_y"}
