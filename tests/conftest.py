"""Shared fixtures: the two problem files of the repository."""

from __future__ import annotations

from pathlib import Path

import pytest

from hopplan.problem import Problem, load_problem

ROOT = Path(__file__).resolve().parents[1]
NPS = ROOT / "problems" / "nps_fss_s3.toml"
AMES = ROOT / "problems" / "ames_irg_s3.toml"


@pytest.fixture(scope="session")
def nps() -> Problem:
    return load_problem(NPS)


@pytest.fixture(scope="session")
def ames() -> Problem:
    return load_problem(AMES)
