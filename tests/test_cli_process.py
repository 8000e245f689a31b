"""The console script as a user runs it, in its own process with its output piped: a finished `plan` or
`simulate` ends without Python's teardown (cli.main), and still every line is printed, every file is
there and the exit code is the command's; a failure exits the ordinary way with its code."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from tests.conftest import NPS, ROOT


def _hopplan(*args: object) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hopplan", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def test_plan_process_prints_and_writes_everything(tmp_path: Path) -> None:
    done = _hopplan("plan", NPS, "--direction", -127.5, "--speed", 0.035, "--start-angle", 90, "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    assert [line.split(" ")[0] for line in lines] == ["plan:", "verified", "solver:", "wrote"]
    doc = json.loads((tmp_path / "plan.json").read_text())
    assert lines[-1] == "wrote " + ", ".join(str(tmp_path / name) for name in doc["files"])
    assert sorted(doc["files"]) == sorted(p.name for p in tmp_path.iterdir())
    assert abs(doc["errors"]["speed_frac"]) <= doc["errors"]["speed_tolerance_frac"]


def test_simulate_process_prints_and_writes_everything(tmp_path: Path) -> None:
    done = _hopplan("simulate", NPS, "--start-angle", 90, "--release-angle", 45, "--out", tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1].startswith("wrote ")
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["momentum_check"]["relative_error"] < 1e-9
    assert {p.name for p in tmp_path.iterdir()} == {"trajectory.csv", "summary.json", "ghost.png", "momentum.png",
                                                    "joint.png"}


def test_failed_plan_process_keeps_its_exit_code(tmp_path: Path) -> None:
    done = _hopplan("plan", NPS, "--direction", -100, "--speed", 0.04, "--start-angle", 90, "--out", tmp_path / "p")
    assert done.returncode == 3
    assert done.stderr.startswith("hopplan: error: target 0.04 m/s toward -100.00 deg is not reachable")
    assert done.stdout == "" and not (tmp_path / "p").exists()
