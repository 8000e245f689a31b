"""Shared fixtures and helpers: the two problem files of the repository, the CLI run in-process."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.problem import Problem, load_problem

# Solvers are built in every test, never loaded from (or compiled into) the user's cache of compiled
# solvers (hopplan.plan.compiled); tests/test_plan_compiled.py turns it on in a folder of its own.
os.environ["HOPPLAN_CACHE_DIR"] = ""

ROOT = Path(__file__).resolve().parents[1]
NPS = ROOT / "problems" / "nps_fss_s3.toml"
AMES = ROOT / "problems" / "ames_irg_s3.toml"


@pytest.fixture(scope="session")
def nps() -> Problem:
    return load_problem(NPS)


@pytest.fixture(scope="session")
def ames() -> Problem:
    return load_problem(AMES)


def run(*args: object):
    """The hopplan CLI run in-process with these arguments (each turned into a string)."""
    return CliRunner().invoke(build_app(), [str(a) for a in args])


def one_line(result, code: int, *words: str) -> str:
    """Exit `code` with one error line (no traceback) that contains every word; that line."""
    assert result.exit_code == code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hopplan: error: "), result.stderr
    assert "Traceback" not in result.output
    for word in words:
        assert word in lines[0], (word, lines[0])
    return lines[0]


def diagnosed(recording: Path, problem: Path, tmp_path: Path) -> tuple[dict, str]:
    """`hopplan diagnose` run as a user would, with --json: exit 0, its JSON and its printed report."""
    result = run("diagnose", recording, "--problem", problem, "--out", tmp_path / "d", "--json", tmp_path / "d.json")
    assert result.exit_code == 0, result.output
    return json.loads((tmp_path / "d.json").read_text()), result.output


def assert_nominal(diagnosis: dict) -> None:
    """The diagnosis named nothing and said that the nominal model explains the recording within its noise."""
    assert diagnosis["effects"] == [], diagnosis["verdict"]
    assert diagnosis["verdict"].startswith("Nothing significant"), diagnosis["verdict"]
    assert diagnosis["verdict_kind"] == "nominal"


def refused(result, *words: str) -> str:
    """Bad input: exit 2 with one error line (no traceback) that contains every word."""
    return one_line(result, 2, *words)


class CommandProfile:
    """A command itself as the replayed joint (what the ideal servo flies): q [rad], qd [rad/s] at t."""

    def __init__(self, command) -> None:
        self.command = command

    def values(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a = np.array([self.command.at(x) for x in np.atleast_1d(t)])
        return a[:, 0], a[:, 1]
