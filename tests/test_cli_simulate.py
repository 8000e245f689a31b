"""`hopplan simulate`: files written, what it prints, bad options."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.io.recording import read_recording

from .conftest import NPS, run


def test_simulate_writes_recording_summary_and_figures(tmp_path):
    out = tmp_path / "sim"
    result = run("simulate", NPS, "--start-angle", 90, "--release-angle", 45, "--duration", 5, "--out", out)
    assert result.exit_code == 0, result.output
    assert "AB1:" in result.stdout and "momentum conserved" in result.stdout
    for name in ("trajectory.csv", "summary.json", "ghost.png", "momentum.png", "joint.png"):
        assert (out / name).stat().st_size > 0
    assert not list(out.glob(".*part*"))
    rec = read_recording(out / "trajectory.csv")  # the simulator's output reads as a recording
    assert rec.meta["problem"] == "nps_fss_s3" and float(rec.meta["release_angle_deg"]) == 45.0
    assert rec.has("q4") and rec.has("q4_cmd")
    assert np.isclose(rec.t[-1], 5.0)
    s = json.loads((out / "summary.json").read_text())
    assert abs(s["release_angle_deg"] - 45.0) < 1e-6
    assert s["momentum_check"]["relative_error"] < 1e-9
    for v in ("ab1", "ab2"):
        assert {"vx", "vy", "speed", "direction_deg", "spin_deg_s"} <= set(s[v])
    # Equal and opposite momenta of equal-mass vehicles: opposite velocities.
    assert abs(abs(s["ab1"]["direction_deg"] - s["ab2"]["direction_deg"]) - 180.0) < 1e-6


def test_release_angle_outside_limits_is_exit_2(tmp_path):
    result = run("simulate", NPS, "--release-angle", 100, "--out", tmp_path)
    assert result.exit_code == 2
    assert "release angle 100 deg is outside the q4 joint limits" in result.stderr
    assert not (tmp_path / "trajectory.csv").exists()


def test_unknown_servo_is_exit_2(tmp_path):
    result = run("simulate", NPS, "--servo", "magic", "--out", tmp_path)
    assert result.exit_code == 2 and "unknown servo model 'magic'" in result.stderr


def test_every_subcommand_has_one_line_help():
    top = subprocess.run([sys.executable, "-m", "hopplan", "--help"], capture_output=True, text=True, check=True)
    assert "simulate" in top.stdout
    app = build_app()
    for cmd in app.registered_commands:
        assert cmd.help and "\n" not in cmd.help.strip(), cmd.name


def test_version_is_the_package_version():
    from importlib.metadata import version

    import hopplan

    result = run("--version")
    assert result.exit_code == 0
    assert result.stdout.strip() == f"hopplan {hopplan.__version__}"
    assert hopplan.__version__ == version("hopplan")  # pyproject.toml reads the same constant


def test_usage_lines_read_plainly():
    app = build_app()
    for cmd in app.registered_commands:
        result = CliRunner().invoke(app, [cmd.name, "--help"], prog_name="hopplan")
        usage = result.stdout.splitlines()[0]
        assert result.exit_code == 0 and usage.startswith(f"Usage: hopplan {cmd.name} [OPTIONS]"), usage
        assert not set("{}<>") & set(usage), usage
    shown = subprocess.run([sys.executable, "-m", "hopplan", "simulate", "--help"], capture_output=True, text=True,
                           check=True)
    assert shown.stdout.startswith("Usage: hopplan simulate [OPTIONS] PROBLEM\n")


def test_help_and_version_import_no_heavy_library():
    """`hopplan --help` answers before numpy, matplotlib, CasADi, Pinocchio, SciPy or Dask load."""
    heavy = ("numpy", "matplotlib", "casadi", "pinocchio", "scipy", "dask", "rosbags", "pydantic", "mujoco")
    probe = ("import runpy, sys\n"
             "sys.argv = ['hopplan', sys.argv[1]]\n"
             "try:\n    runpy.run_module('hopplan', run_name='__main__')\n"
             "except SystemExit:\n    pass\n"
             f"print(sorted(m for m in {heavy!r} if m in sys.modules))")
    for flag in ("--help", "--version"):
        shown = subprocess.run([sys.executable, "-c", probe, flag], capture_output=True, text=True, check=True)
        assert shown.stdout.strip().splitlines()[-1] == "[]", (flag, shown.stdout)
