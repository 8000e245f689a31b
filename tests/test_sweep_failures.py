"""Sweeps that cannot run or whose every row fails say so (issue 12): one line and a non-zero exit."""

from __future__ import annotations

import os
import subprocess
import sys

from typer.testing import CliRunner

from hopplan.cli import build_app

from .conftest import NPS, ROOT


def test_a_malformed_scheduler_address_is_one_line_without_a_late_traceback(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "hopplan", "sweep", str(NPS), "--scheduler", "notaurl", "--out",
                        str(tmp_path / "sw")], env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines() == [
        "hopplan: error: --scheduler notaurl: not a Dask scheduler address (tcp://HOST:PORT): missing port number "
        "in address 'notaurl'"]
    assert not (tmp_path / "sw").exists()


def test_a_sweep_whose_every_row_failed_exits_1_and_its_table_says_why(tmp_path):
    # 100 deg is outside the q4 limits [-120, 90] deg: each row fails with that reason.
    result = CliRunner().invoke(build_app(), ["sweep", str(NPS), "--start-angle", "100", "--release-angles",
                                              "45,30", "--workers", "1", "--out", str(tmp_path / "sw")])
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("hopplan: error: 2 of 2 rows could not be flown (see status); "
                                                   "first: start angle 100 deg is outside the q4 joint limits")
    assert "Traceback" not in result.output
    assert (tmp_path / "sw" / "sweep.csv").read_text().count("outside the q4 joint limits") == 2


def test_a_sweep_with_some_failed_rows_still_succeeds(tmp_path):
    result = CliRunner().invoke(build_app(), ["sweep", str(NPS), "--start-angles", "100,90", "--release-angles",
                                              "45", "--workers", "1", "--out", str(tmp_path / "sw")])
    assert result.exit_code == 0, result.output
    assert "1 of 2 rows could not be flown" in result.stdout
    assert (tmp_path / "sw" / "sweep.csv").exists()
