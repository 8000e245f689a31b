"""Outputs are exclusive and whole: concurrent runs, interrupts and colliding paths (issue 12).

A user sees: one run into an output at a time (a second refuses with one line), an
output folder holding the previous complete set or the new one, Ctrl-C as exit 130
and one line, and an output that would overwrite an input or another output refused.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hopplan.diagnose.synth import synthesize
from hopplan.io.output import atomic_path, check_output, command_outputs
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import NPS, ROOT, one_line, run

SIMULATE = ["simulate", NPS, "--duration", 2]


def tree(root: Path) -> dict[str, bytes]:
    """Every file under `root` and its bytes (folders as b'')."""
    return {str(p.relative_to(root)): (p.read_bytes() if p.is_file() else b"") for p in sorted(root.rglob("*"))}


def hopplan(*args, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-m", "hopplan", *map(str, args)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


# --- unique temporaries, exclusive outputs -----------------------------------------------------------------


def test_two_writers_of_one_file_get_their_own_temporaries(tmp_path):
    out = tmp_path / "x.csv"
    with atomic_path(out) as a, atomic_path(out) as b:
        assert a != b and a.parent == b.parent == tmp_path
        a.write_text("first\n")
        b.write_text("second\n")
    assert out.read_text() == "first\n"  # the last to finish wins, whole
    assert [p.name for p in tmp_path.iterdir()] == ["x.csv"]


def test_a_second_run_into_a_locked_output_refuses_and_writes_nothing(tmp_path):
    out = tmp_path / "x.csv"
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / ".x.csv.lock").write_text(f"{holder.pid}\n")
        one_line(run("synth", NPS, "--duration", 2, "--out", out), 2, f"--out {out}",
                 f"another hopplan run (process {holder.pid}) is writing it")
        assert not out.exists()
        assert (tmp_path / ".x.csv.lock").read_text() == f"{holder.pid}\n"  # the other run's lock is kept
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.parametrize("args", [SIMULATE, ["sweep", NPS, "--release-angles", 45, "--workers", 1]])
def test_a_second_run_into_a_locked_output_folder_refuses_and_leaves_it(tmp_path, args):
    out = tmp_path / "o"
    assert run(*args, "--out", out).exit_code == 0
    before = tree(tmp_path)
    holder = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / ".o.lock").write_text(f"{holder.pid}\n")
        one_line(run(*args, "--out", out), 2, f"--out {out}", f"another hopplan run (process {holder.pid})")
        (tmp_path / ".o.lock").unlink()
        assert tree(tmp_path) == before
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_run_that_died_is_taken_over(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".x.csv.lock").write_text(f"{dead.pid}\n")
    result = run("synth", NPS, "--duration", 2, "--out", tmp_path / "x.csv")
    assert result.exit_code == 0, result.output
    assert read_recording(tmp_path / "x.csv").t.size > 100
    assert sorted(tree(tmp_path)) == ["x.csv"]  # the lock is gone with the run


def test_concurrent_synth_runs_leave_one_whole_recording(tmp_path):
    out = tmp_path / "x.csv"
    runs = [hopplan("synth", NPS, "--duration", 2, "--seed", seed, "--out", out) for seed in (1, 2, 3)]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in runs]
    for rc, err in results:
        assert "Traceback" not in err, err
        assert rc == 0 or (rc == 2 and "another hopplan run" in err and len(err.strip().splitlines()) == 1), err
    assert any(rc == 0 for rc, _ in results)
    rec = read_recording(out)  # whole: every row has its cells
    assert rec.t.size > 100
    assert sorted(tree(tmp_path)) == ["x.csv"]


def test_concurrent_sweeps_into_one_folder_leave_one_whole_set(tmp_path):
    """Issue 12: two sweeps into one --out folder gave a traceback in 1 of 3 trials."""
    out = tmp_path / "sw"
    runs = [hopplan("sweep", NPS, "--release-angles", angles, "--workers", 1, "--out", out)
            for angles in ("60,45", "45,30")]
    results = [(p.wait(timeout=300), p.stderr.read()) for p in runs]
    for rc, err in results:
        assert "Traceback" not in err, err
        assert rc == 0 or (rc == 2 and "another hopplan run" in err and len(err.strip().splitlines()) == 1), err
    assert any(rc == 0 for rc, _ in results)
    assert sorted(tree(tmp_path)) == ["sw", "sw/launch_direction.png", "sw/launch_speed.png", "sw/sweep.csv",
                                      "sw/sweep.md"]
    rows = (out / "sweep.csv").read_text().strip().splitlines()[1:]
    assert [r.split(",")[1] for r in rows] in (["60", "45"], ["45", "30"]), rows  # one run's rows, whole


# --- an interrupted or failed run leaves the previous complete set ---------------------------------------


def _interrupt_in(monkeypatch, target: str, error: type[BaseException] = KeyboardInterrupt) -> None:
    def stop(*args, **kwargs):
        raise error()

    monkeypatch.setattr(target, stop)


@pytest.mark.parametrize("where", ["hopplan.io.hopfiles.momentum_plot", "hopplan.io.hopfiles.joint_plot"])
def test_ctrl_c_while_writing_a_folder_leaves_the_previous_set(tmp_path, monkeypatch, where):
    out = tmp_path / "sim"
    assert run(*SIMULATE, "--out", out).exit_code == 0
    before = tree(tmp_path)
    _interrupt_in(monkeypatch, where)  # trajectory.csv, summary.json and ghost.png are already written by then
    one_line(run(*SIMULATE, "--start-angle", 60, "--out", out), 130, "interrupted")
    assert tree(tmp_path) == before


def test_ctrl_c_while_writing_a_new_folder_leaves_nothing(tmp_path, monkeypatch):
    _interrupt_in(monkeypatch, "hopplan.io.hopfiles.momentum_plot")
    one_line(run(*SIMULATE, "--out", tmp_path / "a" / "sim"), 130, "interrupted")
    assert tree(tmp_path) == {}


def test_a_plan_interrupted_after_commands_csv_keeps_the_older_plan(tmp_path, monkeypatch):
    out = tmp_path / "plan"
    assert run("plan", NPS, "--direction", 120, "--speed", 0.04, "--out", out).exit_code == 0
    before = tree(tmp_path)
    _interrupt_in(monkeypatch, "hopplan.plan.files.write_hop")
    one_line(run("plan", NPS, "--direction", 125, "--speed", 0.04, "--out", out), 130, "interrupted")
    assert tree(tmp_path) == before


def test_a_failure_while_writing_leaves_the_previous_set(tmp_path, monkeypatch):
    out = tmp_path / "sw"
    args = ["sweep", NPS, "--release-angles", "45,30", "--workers", 1, "--out", out]
    assert run(*args).exit_code == 0
    before = tree(tmp_path)
    _interrupt_in(monkeypatch, "hopplan.figures.sweep.direction_plot", MemoryError)
    assert isinstance(run(*args[:3], "50,30", *args[4:]).exception, MemoryError)
    assert tree(tmp_path) == before


@pytest.mark.parametrize("command", ["sweep", "diagnose"])
def test_ctrl_c_while_a_sweep_or_a_diagnosis_writes_leaves_the_previous_set(tmp_path, monkeypatch, command):
    out = tmp_path / "o"
    if command == "sweep":
        first, second = (["sweep", NPS, "--release-angles", angles, "--workers", 1, "--out", out]
                         for angles in ("45,30", "50,30"))
        where = "hopplan.figures.sweep.direction_plot"  # sweep.csv, sweep.md and launch_speed.png are written
    else:
        first, second = (["diagnose", _recording(tmp_path / f"r{seed}.csv", seed), "--problem", NPS, "--out", out,
                          "--json", tmp_path / "d.json"] for seed in (1, 2))
        where = "hopplan.io.output.write_json"  # both figures are written by then
    assert run(*first).exit_code == 0
    before = tree(tmp_path)
    _interrupt_in(monkeypatch, where)
    one_line(run(*second), 130, "interrupted")
    assert tree(tmp_path) == before


def _recording(path: Path, seed: int) -> Path:
    """A short synthetic NPS recording (2 s after the rest)."""
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], seed, duration_s=2.0)
    write_recording(path, cols, meta)
    return path


def test_library_writes_outside_a_command_run_are_immediate(tmp_path):
    with command_outputs():
        check_output(tmp_path / "claimed", "--out", folder=True)
        with atomic_path(tmp_path / "claimed" / "a.txt") as tmp:
            tmp.write_text("a")
        with atomic_path(tmp_path / "free.txt") as tmp:
            tmp.write_text("b")
        assert (tmp_path / "free.txt").exists() and not (tmp_path / "claimed" / "a.txt").exists()
    assert (tmp_path / "claimed" / "a.txt").read_text() == "a"


@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("delay_s", [0.0, 1.0])  # workers still idle (waiting for a row), and flying rows
def test_ctrl_c_of_a_multi_process_sweep_is_one_line_and_exit_130(tmp_path, delay_s):
    out = tmp_path / "sw"
    p = hopplan("sweep", NPS, "--release-range", "60:-60:-0.5", "--workers", 2, "--out", out,
                start_new_session=True)
    children = Path(f"/proc/{p.pid}/task/{p.pid}/children")
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and p.poll() is None and len(children.read_text().split()) < 2:
        time.sleep(0.02)
    time.sleep(delay_s)
    assert p.poll() is None, p.stderr.read()
    os.killpg(p.pid, signal.SIGINT)  # as the terminal does: to the whole process group
    rc = p.wait(timeout=120)
    err = p.stderr.read()
    assert rc == 130, err
    assert err.strip().splitlines() == ["hopplan: error: interrupted; the outputs were left as they were"], err
    assert not tmp_path.exists() or tree(tmp_path) == {}


# --- outputs that collide with inputs or each other ---------------------------------------------------------


def test_synth_out_equal_to_its_problem_file_is_refused(tmp_path):
    problem = tmp_path / "nps.toml"
    shutil.copy(NPS, problem)
    one_line(run("synth", problem, "--duration", 2, "--out", problem), 2, f"{problem}: the problem file is also",
             "overwrite its own input")
    assert problem.read_bytes() == NPS.read_bytes() and sorted(tree(tmp_path)) == ["nps.toml"]


def test_diagnose_json_onto_one_of_its_figures_is_refused(tmp_path):
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 1, duration_s=2.0)
    rec = tmp_path / "r.csv"
    write_recording(rec, cols, meta)
    one_line(run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "d", "--json", tmp_path / "d" /
                 "trajectories.png"), 2, "--json", "written twice", "--out")
    assert sorted(tree(tmp_path)) == ["r.csv"]


def test_diagnose_reading_its_own_output_folder_file_is_refused(tmp_path):
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 1, duration_s=2.0)
    rec = tmp_path / "r.csv"
    write_recording(rec, cols, meta)
    one_line(run("diagnose", rec, "--problem", NPS, "--out", tmp_path / "d", "--json", rec), 2,
             "the recording is also the output --json")
    assert sorted(tree(tmp_path)) == ["r.csv"]


@pytest.mark.skipif(not Path("/proc/self").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("args", [["synth", NPS, "--duration", 2, "--out"], [*SIMULATE, "--out"],
                                  ["export", NPS, "--urdf"]])
def test_output_under_proc_is_refused_up_front(args):
    one_line(run(*args, "/proc/hopplan_x"), 2, "/proc/hopplan_x", "cannot write in /proc")
