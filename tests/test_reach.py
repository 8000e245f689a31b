"""The reachable set: the grid across the joint limits, the envelope, its files and CLI."""

from __future__ import annotations

import csv
import itertools
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from hopplan import reach as rc
from hopplan.cli import build_app
from hopplan.errors import InputError
from hopplan.model import model_of
from hopplan.problem import load_problem
from hopplan.sweep import PairFlyer

PROBLEMS = Path(__file__).resolve().parents[1] / "problems"
AMES = PROBLEMS / "ames_irg_s3.toml"
STEP = math.radians(70.0)  # Ames q4 limits [-120, 90] deg: 4 angles, 12 pairs
SECTOR = math.radians(5.0)


@pytest.fixture(scope="module")
def ames():
    return load_problem(AMES)


@pytest.fixture(scope="module")
def reach(ames):
    return rc.reachable_set(PairFlyer(model_of(ames), "max"), STEP, SECTOR, workers=2)


def test_grid_spans_the_joint_limits(ames):
    angles = rc.joint_grid(model_of(ames), math.radians(25.0))
    q4 = ames.joints.q4
    assert angles[0] == pytest.approx(q4.lower) and angles[-1] == pytest.approx(q4.upper)
    gaps = [b - a for a, b in itertools.pairwise(angles)]
    assert max(gaps) <= math.radians(25.0) + 1e-12 and min(gaps) == pytest.approx(max(gaps))
    points = rc.reach_points(model_of(ames), STEP)
    assert len(points) == 4 * 3 and all(p.start_rad != p.release_rad for p in points)
    with pytest.raises(InputError, match="--step must be above 0"):
        rc.joint_grid(model_of(ames), 0.0)


def test_envelope_is_the_fastest_flown_pair_of_each_direction_sector(reach):
    flown = [r for r in reach.rows if r.ok]
    assert 0 < len(flown) < len(reach.rows)  # pairs that release at a joint limit cannot brake
    assert set(reach.envelope) <= set(flown)

    def sector(row):
        return math.floor((row.release.ab1.direction_rad + math.pi) / SECTOR)

    tops = {sector(r): r.release.ab1.speed_m_s for r in reach.envelope}
    assert len(tops) == len(reach.envelope)  # one row per sector
    assert {sector(r) for r in flown} == set(tops)  # every sector any pair reaches
    for row in flown:
        assert row.release.ab1.speed_m_s <= tops[sector(row)]
    directions = [r.release.ab1.direction_rad for r in reach.envelope]
    assert directions == sorted(directions)


def test_envelope_rows_are_fastest_tosses_with_zero_momentum(ames, reach):
    m1 = ames.links.L1.mass_kg + ames.links.L2.mass_kg
    m2 = ames.links.L3.mass_kg + ames.links.L4.mass_kg
    for row in reach.envelope:
        c = row.columns()
        assert c["binding_limit"] and c["status"] == "ok"
        assert m1 * c["ab1_vx"] + m2 * c["ab2_vx"] == pytest.approx(0.0, abs=1e-9)
        assert m1 * c["ab1_vy"] + m2 * c["ab2_vy"] == pytest.approx(0.0, abs=1e-9)
        # A fastest toss runs at a rate no limit of the command exceeds.
        assert abs(c["release_rate_deg_s"]) <= math.degrees(ames.command.max_velocity_rad_s) + 1e-6


def test_write_reach_files(ames, reach, tmp_path):
    paths = rc.write_reach(reach, PairFlyer(model_of(ames), "max"), tmp_path, step_deg=70.0, sector_deg=5.0)
    assert [p.name for p in paths] == ["reach.csv", "reach.md", "reach_grid.csv", "reach.png"]
    with paths[0].open() as f:
        assert len(list(csv.DictReader(f))) == len(reach.envelope)
    with paths[2].open() as f:
        assert len(list(csv.DictReader(f))) == len(reach.rows)
    md = paths[1].read_text()
    assert f"{sum(r.ok for r in reach.rows)} of {len(reach.rows)} (start, release) pairs" in md
    assert "Mode max: the fastest toss" in md and "ames_irg_s3.toml" in md
    assert paths[3].read_bytes()[:4] == b"\x89PNG"


def test_cli_reach(tmp_path):
    out = tmp_path / "reach"
    result = CliRunner().invoke(build_app(), ["reach", str(AMES), "--step", "105", "--workers", "1",
                                              "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "pairs inside the q4 joint limits could be flown" in result.output
    assert "Fastest: AB1" in result.output
    assert {p.name for p in out.iterdir()} == {"reach.csv", "reach.md", "reach_grid.csv", "reach.png"}


@pytest.mark.parametrize(("args", "message"), [
    (["--step", "0"], "--step must be above 0"),
    (["--sector", "-5"], "--sector must be above 0"),
    (["--mode", "slow"], "--mode: unknown mode 'slow'"),
])
def test_cli_reach_bad_options(tmp_path, args, message):
    out = tmp_path / "reach"
    result = CliRunner().invoke(build_app(), ["reach", str(AMES), *args, "--out", str(out)])
    assert result.exit_code == 2 and message in result.output and not out.exists()
