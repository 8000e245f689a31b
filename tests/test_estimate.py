"""Long sweeps, reach runs and studies: an estimate line before they start and a progress bar with the
time left, both on stderr (stdout keeps only the results)."""

from __future__ import annotations

import re
from pathlib import Path

from typer.testing import CliRunner

from hopplan.cli import _sweeping, build_app
from hopplan.diagnose import study

NPS = Path(__file__).resolve().parents[1] / "problems" / "nps_fss_s3.toml"
ESTIMATE = re.compile(r"^(sweep|reach) nps_fss_s3 \((servo|max) mode\): (\d+) rows on (1 process|\d+ processes), "
                      r"about \d+(\.\d)? (s|min|h) of flying them \((\d+) ms a row, timed on (\d) rows here\)$")


def _run(tmp_path: Path, *args: str):
    result = CliRunner().invoke(build_app(), [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 0, result.output
    return result


def test_a_run_past_the_threshold_prints_its_estimate_on_stderr(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(_sweeping, "ESTIMATE_ROWS", 7)  # the real threshold (500 rows) takes seconds here
    result = _run(tmp_path, "sweep", str(NPS), "--release-range", "60:30:-5", "--workers", "1")
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    match = ESTIMATE.match(lines[0])
    assert match, lines[0]
    assert (match[3], match[4], match[8]) == ("7", "1 process", "5")
    assert int(match[7]) >= 0
    assert "rows on" not in result.stdout and "SA 90 deg, RA 60 deg:" in result.stdout


def test_a_shorter_run_prints_none(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(_sweeping, "ESTIMATE_ROWS", 8)
    result = _run(tmp_path, "sweep", str(NPS), "--release-range", "60:30:-5", "--workers", "1")
    assert result.stderr == ""


def test_reach_prints_its_estimate_with_the_processes_it_runs_on(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr(_sweeping, "ESTIMATE_ROWS", 50)
    result = _run(tmp_path, "reach", str(NPS), "--step", "30", "--workers", "2")  # 8 angles: 56 pairs
    match = ESTIMATE.match(result.stderr.strip())
    assert match, result.stderr
    assert (match[1], match[2], match[3], match[4]) == ("reach", "max", "56", "2 processes")


def test_progress_bar_shows_rows_elapsed_and_time_left_on_a_terminal(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("TTY_COMPATIBLE", "1")  # rich draws the bar only on a terminal
    result = _run(tmp_path, "sweep", str(NPS), "--release-range", "60:30:-5", "--workers", "1")
    text = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", result.stderr)
    # the last frame: description, bar, rows done/total, elapsed, remaining (ETA)
    assert re.search(r"sweep nps_fss_s3 \(servo mode\) .*7/7 \d:\d\d:\d\d \d:\d\d:\d\d", text), text[-500:]
    assert "\x1b" not in result.stdout and "7/7" not in result.stdout


def test_the_diagnosis_study_prints_its_estimate_and_its_progress(tmp_path, monkeypatch, capsys) -> None:
    """results/make_diagnose.sh runs for minutes: it says how long first, then shows recordings done and time left."""
    monkeypatch.setattr(study, "STUDIED", ("nominal",))  # two short recordings, not the 110 of the results
    monkeypatch.setenv("TTY_COMPATIBLE", "1")
    study.main([str(tmp_path / "s"), "--per-effect", "2", "--duration", "3", "--workers", "1"])
    err = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", capsys.readouterr().err)
    assert re.match(r"diagnosis study: 2 recordings on 1 process, about \d+ s of diagnosing the rest \(the first "
                    r"took \d+ s here; others may take longer\)\n", err), err[:300]
    assert re.search(r"diagnosis study .*2/2 \d:\d\d:\d\d \d:\d\d:\d\d", err), err[-300:]
    assert "first named effect right: 2/2" in (tmp_path / "s" / "summary.md").read_text()
