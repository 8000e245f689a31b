"""Absurd run options are refused with their reason before anything is allocated (issue 12): exit 2, one line."""

from __future__ import annotations

import math
import re

import pytest

from hopplan.model import HopModel
from hopplan.problem import MAX_DURATION_S, load_problem
from hopplan.reach import MAX_PAIRS, joint_grid

from .conftest import NPS, refused, run


@pytest.mark.parametrize("command", ["simulate", "synth"])
def test_a_run_longer_than_the_longest_is_refused(tmp_path, command):
    out = tmp_path / ("sim" if command == "simulate" else "x.csv")
    refused(run(command, NPS, "--duration", "1e9", "--out", out), "duration",
            f"longer than the longest run, {MAX_DURATION_S:g} s")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("value", "words"), [
    ("nan", ["release time nan s", "within the run"]),
    ("-1", ["release time -1 s", "from 0 s"]),
    ("25", ["release time 25 s", "before its end at 20 s"]),  # the run is 20 s long
])
def test_a_release_time_outside_the_run_is_refused(tmp_path, value, words):
    refused(run("simulate", NPS, "--release-time", value, "--out", tmp_path / "sim"), *words)
    assert list(tmp_path.iterdir()) == []


def test_a_release_time_within_the_run_is_flown(tmp_path):
    result = run("simulate", NPS, "--release-time", "0.8", "--duration", "3", "--out", tmp_path / "sim")
    assert result.exit_code == 0, result.output
    assert "released at t = 0.800 s" in result.output


def test_a_negative_seed_is_refused(tmp_path):
    refused(run("synth", NPS, "--seed", "-1", "--duration", "2", "--out", tmp_path / "x.csv"), "--seed -1")
    assert list(tmp_path.iterdir()) == []


def test_a_reach_step_with_too_many_pairs_is_refused_with_the_step_that_fits(tmp_path):
    line = refused(run("reach", NPS, "--step", "0.001", "--out", tmp_path / "r"), "--step 0.001 deg",
                   "4.41e+10 start and release pairs", "more than 100000")
    least = float(re.search(r"at least ([0-9.]+) deg", line).group(1))
    assert 0.6 < least < 0.7  # over the 210 deg joint range
    n = len(joint_grid(HopModel(load_problem(NPS)), math.radians(least)))  # the step named is accepted
    assert n * (n - 1) <= MAX_PAIRS
    assert list(tmp_path.iterdir()) == []


def test_export_refuses_an_infinite_mass_and_writes_no_urdf(tmp_path):
    bad = tmp_path / "p.toml"
    bad.write_text(NPS.read_text().replace("mass_kg = 10.0", "mass_kg = inf", 1))
    refused(run("export", bad, "--urdf", tmp_path / "x.urdf"), f"{bad}: links.L1.mass_kg", "finite")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]


def test_a_release_range_with_too_many_angles_is_refused(tmp_path):
    refused(run("sweep", NPS, "--release-range", "60:-60:-1e-9", "--out", tmp_path / "sw"),
            "--release-range: '60:-60:-1e-9' gives 1.2e+11 angles, more than the 100000 rows")
    assert list(tmp_path.iterdir()) == []


def test_a_grid_with_too_many_rows_is_refused(tmp_path):
    starts = ",".join(str(a) for a in range(-120, 90))  # 210 start angles
    refused(run("sweep", NPS, "--start-angles", starts, "--release-range", "90:-120:-0.3", "--out", tmp_path / "sw"),
            "210 start and 701 release angles", "more than the 100000 a sweep flies")
    assert list(tmp_path.iterdir()) == []
