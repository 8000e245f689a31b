"""The verdict's parts: the residual's shape, and the noise test's chi-square against the rest
segment's noise (a recording noisier in motion than at rest is not explained within its noise)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hopplan.diagnose.synth import synthesize
from hopplan.diagnose.verdict import shape
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem
from tests.conftest import NPS, run

T = np.linspace(0.0, 6.0, 300)


@pytest.mark.parametrize(("x", "kind"), [
    (4.0 + 0.1 * np.sin(7.0 * T), "offset"),
    (np.where(T < 2.5, 0.0, 6.0), "step at 2.5"),
    (0.4 * T**2, "growing drift"),
    (-3.0 * T, "growing drift"),
    (8.0 * np.exp(-T), "fading offset"),
    (5.0 * np.sin(2.0 * np.pi * T / 1.3), "oscillation (period about 1.3 s)"),
])
def test_shape_names_the_residual_form(x: np.ndarray, kind: str) -> None:
    assert shape(T, x).startswith(kind)


def test_noise_beyond_the_rest_segment_is_unexplained(tmp_path: Path) -> None:
    """AB2's x twice as noisy after the toss start as at rest: every window mean stays in its band,
    but its reduced chi2 (about 5) is far above its F limit; nothing is named, the misfit is AB2's."""
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 5, duration_s=6.0)
    rec = tmp_path / "noisy.csv"
    write_recording(rec, cols, meta)
    t, x = read_recording(rec).t, cols["ab2_x"]
    sigma = float(np.nanstd(np.diff(x[t < 0.9])) / np.sqrt(2.0))
    cols["ab2_x"] = np.where(t > 1.0, x + np.random.default_rng(0).normal(0.0, 2.0 * sigma, t.size), x)
    write_recording(rec, cols, meta)
    r = run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "o", "--json", tmp_path / "d.json")
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["verdict_kind"] == "unexplained" and d["effects"] == [], d["verdict"]
    test = d["assessment"]["noise_test"]["nominal"]["channels"]
    assert not test["ab2_x"]["consistent"] and test["ab2_x"]["reduced_chi2"] > 3.0
    assert all(v["consistent"] for c, v in test.items() if c != "ab2_x")
    where = d["assessment"]["where"]
    assert where["bodies"] == ["AB2"] and where["channels"] == ["ab2_x"]
    assert "unexplained mismatch" in r.output and "(above)" in r.output


@pytest.mark.parametrize(("bump_m", "kind"), [(1e-4, "nominal"), (5e-4, "unexplained")])
def test_a_quiet_mocap_calls_no_misfit_below_the_models_floor(tmp_path: Path, bump_m: float, kind: str) -> None:
    """A 0.1 mm mocap: a smooth 1 s bump in AB1's x, in the coast, is a mismatch where it is
    beyond the model's accuracy (`locate.MODEL_WINDOW`, 0.2 mm) and none where it is below it,
    although its window mean leaves BAND_Z of the noise's standard errors either way."""
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 3, duration_s=6.0, position_noise_m=1e-4,
                            angle_noise_rad=5e-4)
    t = cols["t"]
    cols["ab1_x"] = cols["ab1_x"] + bump_m * np.exp(-0.5 * ((t - 5.0) / 0.25) ** 2)
    rec = tmp_path / "quiet.csv"
    write_recording(rec, cols, meta)
    r = run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "o", "--json", tmp_path / "d.json")
    assert r.exit_code == 0, r.output
    d = json.loads((tmp_path / "d.json").read_text())
    assert d["verdict_kind"] == kind and d["effects"] == [], d["verdict"]
    if kind == "unexplained":
        assert "ab1_x" in d["assessment"]["where"]["channels"] and "coast" in d["assessment"]["where"]["phases"]
