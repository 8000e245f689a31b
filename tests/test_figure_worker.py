"""The forked figure worker (figures.worker): the same files as drawing in-process, written through the
command run's outputs, and a failure in the worker drawn (and raised) in the command's own process."""

from __future__ import annotations

import os
from contextlib import nullcontext
from pathlib import Path

import numpy as np
import pytest

from hopplan.figures import worker
from hopplan.figures.hop import joint_plot
from hopplan.io.output import check_output, command_outputs

T = np.linspace(0.0, 2.0, 201)
SERIES = {"commanded": {"t": T, "q4": np.sin(T), "q4dot": np.cos(T)},
          "simulated": {"t": T, "q4": np.sin(T - 0.1), "q4dot": np.cos(T - 0.1), "tau4": 0.1 * np.sin(3 * T)}}


def _calls(out: Path) -> list[worker.Call]:
    return [(joint_plot, (SERIES, out / f"joint{k}.png"), {"title": f"joint {k}", "release_time_s": 1.0})
            for k in range(3)]


def _failing(path: Path) -> None:
    raise ValueError(f"cannot draw {path.name}")


def test_worker_files_equal_in_process(tmp_path: Path) -> None:
    here, there = tmp_path / "here", tmp_path / "there"
    worker.draw(_calls(here))  # no worker started: drawn in this process
    with worker.started():
        assert worker._worker is not None, "this test process can fork: a worker must start"
        worker.draw(_calls(there))
    assert worker._worker is None
    for k in range(3):
        a, b = (here / f"joint{k}.png").read_bytes(), (there / f"joint{k}.png").read_bytes()
        assert a[:8] == b"\x89PNG\r\n\x1a\n" and a == b


def test_worker_output_is_committed_with_the_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with command_outputs(), worker.started():
        check_output(out, "--out", folder=True, inside=[f"joint{k}.png" for k in range(3)])
        worker.draw(_calls(out))
        assert not list(out.glob("joint*.png")), "files under a claimed output appear only when the run ends"
    assert sorted(p.name for p in out.iterdir()) == ["joint0.png", "joint1.png", "joint2.png"]


def test_worker_failure_is_raised_here(tmp_path: Path) -> None:
    with worker.started(), pytest.raises(ValueError, match=r"cannot draw bad\.png"):
        worker.draw([(_failing, (tmp_path / "bad.png",), {})])
    assert not (tmp_path / "bad.png").exists()


def test_unused_worker_is_stopped(tmp_path: Path) -> None:
    with worker.started():
        pid = worker._worker.pid
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, 0)  # reaped already


def test_no_figure_when_the_block_fails(tmp_path: Path) -> None:
    for start in (True, False):
        with worker.started() if start else nullcontext(), pytest.raises(RuntimeError), \
                worker.drawing(_calls(tmp_path)):
            raise RuntimeError("the CSV could not be written")
        assert not list(tmp_path.iterdir())


def test_diagnosis_figures_in_the_worker_equal_in_process(tmp_path: Path) -> None:
    """`hopplan diagnose` starts the worker before its diagnosis: the figures travel to it as plain arrays
    (figures.diagnosis.Shown), and it draws the files this process draws."""
    from hopplan.diagnose import diagnose
    from hopplan.diagnose.synth import synthesize
    from hopplan.figures.diagnosis import FIGURES, figures
    from hopplan.io.recording import read_recording, write_recording
    from hopplan.model import HopModel
    from hopplan.problem import load_problem

    model = HopModel(load_problem(Path(__file__).resolve().parent.parent / "problems" / "nps_fss_s3.toml"))
    cols, meta = synthesize(model, [], 3, duration_s=4.0)
    write_recording(tmp_path / "rec.csv", cols, meta)
    d = diagnose(read_recording(tmp_path / "rec.csv"), model, workers=1)
    here, there = tmp_path / "here", tmp_path / "there"
    figures(d, d.nominal_columns, d.refit_columns, here)
    with worker.started((*worker.PRELOAD, "hopplan.figures.diagnosis")):
        assert worker._worker is not None, "this test process can fork: a worker must start"
        figures(d, d.nominal_columns, d.refit_columns, there)
        assert worker._worker is None, "the figures went to the worker"
    for name in FIGURES:
        a, b = (here / name).read_bytes(), (there / name).read_bytes()
        assert a[:8] == b"\x89PNG\r\n\x1a\n" and a == b
