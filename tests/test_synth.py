"""hopplan synth: a recording in the recording format, measured like a testbed, effects concealed."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import read_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

PROBLEM = str(Path(__file__).resolve().parent.parent / "problems" / "nps_fss_s3.toml")
runner = CliRunner()


def test_synth_writes_a_concealed_measured_recording(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    r = runner.invoke(build_app(), ["synth", PROBLEM, "--effect", "table_tilt=ax:0.002,ay:-0.001",
                                    "--seed", "3", "--out", str(out), "--duration", "4"])
    assert r.exit_code == 0, r.output
    text = out.read_text()
    assert "tilt" not in text and "0.002" not in text.split("\nt,")[0]
    rec = read_recording(out)
    t = rec.t
    assert np.allclose(np.diff(t), 0.01)
    rest = t < 0.95
    assert abs(np.std(rec.columns["ab1_x"][rest]) - 0.5e-3) < 0.1e-3  # mocap noise 0.5 mm
    assert abs(np.std(rec.columns["ab1_theta"][rest]) - 0.003) < 0.0006
    res = math.radians(0.088)
    k = rec.columns["q4"] / res
    assert np.allclose(k, np.round(k), atol=1e-6)  # encoder quantised at 0.088 deg
    # The tilt is in there from the recording's start (the 1 s rest too): against the same run
    # without it, AB1 is a t^2 / 2 further along, and already slides in the rest.
    nominal, _ = synthesize(HopModel(load_problem(PROBLEM)), [], 3, duration_s=4)
    assert rec.columns["ab1_x"][-1] - nominal["ab1_x"][-1] == pytest.approx(0.5 * 0.002 * 5.0**2, rel=0.05)
    assert rec.columns["ab1_y"][-1] - nominal["ab1_y"][-1] == pytest.approx(-0.5 * 0.001 * 5.0**2, rel=0.05)
    at_toss = np.flatnonzero(t <= 1.0)[-1]
    assert rec.columns["ab1_x"][at_toss] - nominal["ab1_x"][at_toss] == pytest.approx(0.5 * 0.002, rel=0.05)


def test_synth_rejects_a_bad_effect(tmp_path: Path) -> None:
    out = tmp_path / "run.csv"
    for spec, word in (("gravity=1", "unknown effect"), ("drag=c:abc", "not a number"),
                       ("table_tilt=ax:0.001", "give ay"), ("drag=c:9", "outside")):
        r = runner.invoke(build_app(), ["synth", PROBLEM, "--effect", spec, "--out", str(out)])
        assert r.exit_code == 2, (spec, r.output)
        assert word in r.output
    assert not out.exists()
