"""Output paths a command cannot write, and run lengths it cannot use: one line, exit 2, nothing written."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from hopplan.commands import default_command
from hopplan.diagnose.synth import min_duration_s, synthesize
from hopplan.errors import InputError
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import NPS, refused, run


def tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 1, duration_s=2.0)
    path = tmp_path_factory.mktemp("rec") / "r.csv"
    write_recording(path, cols, meta)
    return path


# --- synth: the run must reach past the release ---------------------------------------------------------


def test_synth_refuses_a_negative_or_too_short_duration(tmp_path):
    need = min_duration_s(default_command(load_problem(NPS)).release_time_s)
    out = tmp_path / "x.csv"
    for duration in ("-1", "0", "0.5", f"{need - 0.002:g}", "nan", "inf"):
        line = refused(run("synth", NPS, "--duration", duration, "--out", out), "duration")
        if duration not in ("nan", "inf"):
            assert f"at least {need:.3f} s" in line and "release_time 2.615 s" in line
    assert tree(tmp_path) == set()


def test_synth_library_refuses_a_too_short_duration():
    with pytest.raises(InputError, match="end before the release"):
        synthesize(HopModel(load_problem(NPS)), [], 0, duration_s=0.5)


def test_synth_at_the_minimum_duration_has_samples_after_the_release(tmp_path):
    need = min_duration_s(default_command(load_problem(NPS)).release_time_s)
    out = tmp_path / "x.csv"
    r = run("synth", NPS, "--duration", f"{need:.3f}", "--out", out)
    assert r.exit_code == 0, r.output
    rec = read_recording(out)
    assert rec.t[-1] > rec.release_time_s


def test_simulate_refuses_a_negative_duration(tmp_path):
    refused(run("simulate", NPS, "--duration", -1, "--out", tmp_path / "sim"), "duration -1")
    assert tree(tmp_path) == set()


# --- diagnose: every output path checked before any work ------------------------------------------------


def test_diagnose_out_is_an_existing_file(tmp_path, recording):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    refused(run("diagnose", recording, "--out", afile), "--out", str(afile), "not a folder")
    assert afile.read_text() == "keep\n" and tree(tmp_path) == {"afile"}


def test_diagnose_json_is_an_existing_folder_and_nothing_is_written(tmp_path, recording):
    (tmp_path / "adir").mkdir()
    refused(run("diagnose", recording, "--out", tmp_path / "o_q", "--json", tmp_path / "adir"),
            "--json", str(tmp_path / "adir"), "is a folder")
    assert tree(tmp_path) == {"adir"}  # no o_q, no figures


def test_diagnose_json_is_the_out_folder(tmp_path, recording):
    refused(run("diagnose", recording, "--out", tmp_path / "o", "--json", tmp_path / "o"), "--json", "--out folder")
    assert tree(tmp_path) == set()


def test_diagnose_animation_path_is_a_folder(tmp_path, recording):
    (tmp_path / "o" / "compare.gif").mkdir(parents=True)
    refused(run("diagnose", recording, "--out", tmp_path / "o", "--animate"), "--out", "compare.gif")
    assert tree(tmp_path) == {"o", "o/compare.gif"}


def test_diagnose_default_out_is_a_file(tmp_path, recording, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").write_text("")
    refused(run("diagnose", recording), "--out out/diagnose", "out is a file, not a folder")
    assert tree(tmp_path) == {"out"}


# --- every command that writes files ---------------------------------------------------------------------

FOLDER_COMMANDS = {
    "simulate": ["simulate", NPS, "--duration", 2],
    "plan": ["plan", NPS, "--direction", 120, "--speed", 0.1],
    "sweep": ["sweep", NPS, "--release-angles", 45],
    "reach": ["reach", NPS, "--step", 60],
}
FILE_COMMANDS = {  # the option naming the file, and the command without it
    "synth": ("--out", ["synth", NPS, "--duration", 2]),
    "export": ("--urdf", ["export", NPS]),
    "import": ("--out", ["import", NPS, "--problem", NPS]),  # the source is never read: --out is checked first
}


@pytest.mark.parametrize("name", FOLDER_COMMANDS)
def test_out_folder_that_is_a_file(tmp_path, name):
    afile = tmp_path / "afile"
    afile.write_text("keep\n")
    refused(run(*FOLDER_COMMANDS[name], "--out", afile), "--out", str(afile), "is a file, not a folder")
    refused(run(*FOLDER_COMMANDS[name], "--out", afile / "sub"), "--out", f"{afile} is a file, not a folder")
    assert afile.read_text() == "keep\n" and tree(tmp_path) == {"afile"}


@pytest.mark.parametrize("name", ["simulate", "plan"])
def test_out_folder_whose_animation_path_is_a_folder(tmp_path, name):
    (tmp_path / "o" / "hop.gif").mkdir(parents=True)
    refused(run(*FOLDER_COMMANDS[name], "--out", tmp_path / "o", "--animate"), "--out", "hop.gif", "is a folder")
    assert tree(tmp_path) == {"o", "o/hop.gif"}


def test_sweep_out_folder_whose_table_path_is_a_folder(tmp_path):
    (tmp_path / "o" / "sweep.csv").mkdir(parents=True)
    refused(run(*FOLDER_COMMANDS["sweep"], "--out", tmp_path / "o"), "--out", "sweep.csv")
    assert tree(tmp_path) == {"o", "o/sweep.csv"}


@pytest.mark.parametrize("name", FILE_COMMANDS)
def test_output_file_that_is_a_folder_or_under_a_file(tmp_path, name):
    option, args = FILE_COMMANDS[name]
    (tmp_path / "adir").mkdir()
    (tmp_path / "afile").write_text("keep\n")
    refused(run(*args, option, tmp_path / "adir"), option, str(tmp_path / "adir"), "is a folder; give a file path")
    refused(run(*args, option, tmp_path / "afile" / "x"), option, f"{tmp_path / 'afile'} is a file, not a folder")
    assert tree(tmp_path) == {"adir", "afile"}


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0, reason="root may write anywhere")
def test_output_in_a_folder_without_write_permission(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        refused(run("synth", NPS, "--duration", 2, "--out", locked / "x.csv"), "--out", "permission denied")
        refused(run(*FOLDER_COMMANDS["simulate"], "--out", locked / "sim"), "--out", "permission denied")
    finally:
        locked.chmod(0o755)
    assert tree(tmp_path) == {"locked"}


# --- recordings without a header row ----------------------------------------------------------------------


def test_recording_without_a_header_row(tmp_path, recording):
    lines = recording.read_text().splitlines(keepends=True)
    for name, keep in (("no_header.csv", [x for x in lines if not x.startswith("t,")]),
                       ("bare.csv", [x for x in lines if not x.startswith(("t,", "#"))])):
        path = tmp_path / name
        path.write_text("".join(keep))
        line = refused(run("diagnose", path, "--problem", NPS, "--out", tmp_path / "o"), str(path), "no header row")
        assert "missing column" not in line
    assert not (tmp_path / "o").exists()
