"""Hostile recordings (issue 12): each fault is one line naming the row, column or key, exit 2, nothing written."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hopplan.diagnose.synth import synthesize
from hopplan.errors import InputError
from hopplan.io.recording import MIN_SAMPLES, check_problem, read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

from .conftest import NPS, refused, run

HEADER_LINES = 7  # six metadata lines and the header row of a synthesized recording


@pytest.fixture(scope="module")
def lines(tmp_path_factory) -> list[str]:
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 1, duration_s=2.0)
    path = tmp_path_factory.mktemp("rec") / "r.csv"
    write_recording(path, cols, meta)
    return path.read_text().splitlines(keepends=True)


def written(tmp_path: Path, lines: list[str], name: str = "r.csv") -> Path:
    path = tmp_path / name
    path.write_text("".join(lines), encoding="utf-8")
    return path


def diagnose_refuses(tmp_path: Path, path: Path, *words: str) -> str:
    """`diagnose --json` refuses with one line, and neither the figures nor the JSON are written."""
    line = refused(run("diagnose", path, "--problem", NPS, "--out", tmp_path / "d", "--json", tmp_path / "d.json"),
                   str(path), *words)
    assert not (tmp_path / "d").exists() and not (tmp_path / "d.json").exists()
    return line


def with_cell(lines: list[str], row: int, column: int, value: str) -> list[str]:
    out = list(lines)
    cells = out[row].rstrip("\n").split(",")
    cells[column] = value
    out[row] = ",".join(cells) + "\n"
    return out


def with_meta(lines: list[str], key: str, value: str) -> list[str]:
    return [f"# {key}: {value}\n" if x.startswith(f"# {key}:") else x for x in lines]


@pytest.mark.parametrize("rows", [2, 4, MIN_SAMPLES - 1])
def test_a_recording_too_short_for_rest_and_toss_is_refused(tmp_path, lines, rows):
    path = written(tmp_path, lines[:HEADER_LINES + rows])
    diagnose_refuses(tmp_path, path, f"{rows} sample(s)", f"at least {MIN_SAMPLES} samples")


@pytest.mark.parametrize(("column", "value"), [(1, "inf"), (4, "-inf"), (7, "nan"), (0, "inf")])
def test_a_non_finite_cell_is_named_by_row_and_column(tmp_path, lines, column, value):
    row = HEADER_LINES + 50
    path = written(tmp_path, with_cell(lines, row, column, value))
    name = lines[HEADER_LINES - 1].split(",")[column].strip()
    diagnose_refuses(tmp_path, path, f"row {row + 1}, column {name}: {value} is not a finite number")


def test_a_non_finite_cell_is_refused_without_json_too(tmp_path, lines):
    path = written(tmp_path, with_cell(lines, HEADER_LINES + 50, 1, "inf"))
    refused(run("diagnose", path, "--problem", NPS, "--out", tmp_path / "d"), "column ab1_x: inf")
    assert not (tmp_path / "d").exists()


def test_a_byte_order_mark_is_read_as_utf8(tmp_path, lines):
    plain = read_recording(written(tmp_path, lines))
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + "".join(lines).encode("utf-8"))
    rec = read_recording(bom)
    assert rec.meta == plain.meta
    assert all(np.array_equal(rec.columns[c], plain.columns[c], equal_nan=True) for c in plain.columns)


@pytest.mark.parametrize(("key", "value", "words"), [
    ("start_angle_deg", "nan", ["metadata start_angle_deg: nan is not a finite number"]),
    ("release_angle_deg", "inf", ["metadata release_angle_deg: inf is not a finite number"]),
    ("release_time", "nan", ["metadata release_time: nan is not a finite number"]),
    ("release_time", "40", ["metadata release_time: 40 s is not within the samples (0 to 3 s)"]),
    ("start_angle_deg", "1.5708", ["start_angle_deg: 1.5708 looks like radians", "give it in degrees"]),
    ("start_angle_deg", "200", ["metadata start_angle_deg 200 deg is outside the q4 joint limits [-120, 90] deg"]),
    ("release_angle_deg", "-150", ["metadata release_angle_deg -150 deg is outside the q4 joint limits"]),
    ("start_angle_deg", "400", ["metadata start_angle_deg: 400 deg is more than a turn"]),
])
def test_metadata_is_checked_like_the_data(tmp_path, lines, key, value, words):
    path = written(tmp_path, with_meta(lines, key, value))
    diagnose_refuses(tmp_path, path, *words)


def test_a_recording_of_another_problem_is_refused(tmp_path, lines):
    path = written(tmp_path, with_meta(lines, "problem", "ames_irg_s3"))
    diagnose_refuses(tmp_path, path, "the header says problem: ames_irg_s3", "(nps_fss_s3)", "--other-problem")


def test_a_recording_of_another_problem_with_other_problem_is_diagnosed_with_a_warning(tmp_path, lines):
    path = written(tmp_path, with_meta(lines, "problem", "ames_irg_s3"))
    result = run("diagnose", path, "--problem", NPS, "--out", tmp_path / "d", "--json", tmp_path / "d.json",
                 "--other-problem")
    assert result.exit_code == 0, result.output
    warning = "the recording's header says problem: ames_irg_s3; it is diagnosed against nps_fss_s3"
    assert f"warning: {warning}" in result.stdout
    assert any(w.startswith(warning) for w in json.loads((tmp_path / "d.json").read_text())["warnings"])


def test_check_problem_passes_a_matching_recording(tmp_path, lines):
    rec = read_recording(written(tmp_path, lines))
    assert check_problem(rec, load_problem(NPS)) == []
    assert math.isclose(rec.start_angle_rad, math.radians(90.0))
    with pytest.raises(InputError, match="header says problem: nps_fss_s3"):
        check_problem(rec, load_problem(NPS).model_copy(update={"name": "other"}))


def _spun(tmp_path: Path, scale: float) -> Path:
    """A 60 s recording whose AB1 keeps turning at 0.3 rad/s after the toss (an unwrapped heading of
    18 rad), with its headings multiplied by `scale`."""
    cols, meta = synthesize(HopModel(load_problem(NPS)), [], 3, duration_s=60.0)
    cols["ab1_theta"] = scale * (cols["ab1_theta"] + 0.3 * cols["t"])
    cols["ab2_theta"] = scale * cols["ab2_theta"]
    path = tmp_path / "spun.csv"
    write_recording(path, cols, meta)
    return path


def test_an_unwrapped_heading_of_a_long_coast_is_read_as_radians(tmp_path):
    rec = read_recording(_spun(tmp_path, 1.0))
    assert np.nanmax(rec.columns["ab1_theta"]) > 4.0 * math.pi


def test_headings_in_degrees_are_refused_naming_the_column(tmp_path):
    with pytest.raises(InputError, match=r"column ab\d_theta: \S+ looks like degrees"):
        read_recording(_spun(tmp_path, math.degrees(1.0)))


def test_a_clock_far_from_zero_keeps_its_resolution(tmp_path):
    """A lab's clock in seconds since an epoch (1.77e9 s): written and read back to 0.1 us, and
    diagnosed as the same recording on a clock from zero (the toss start shifted by the offset)."""
    model = HopModel(load_problem(NPS))
    cols, meta = synthesize(model, [], 4, duration_s=4.0)
    write_recording(tmp_path / "zero.csv", cols, meta)
    offset = 1.766580e9
    write_recording(tmp_path / "epoch.csv", {**cols, "t": cols["t"] + offset},
                    {**meta, "release_time": float(meta["release_time"]) + offset})
    rec = read_recording(tmp_path / "epoch.csv")
    assert np.max(np.abs(rec.t - (cols["t"] + offset))) < 1e-7
    for name, out in (("zero", "a"), ("epoch", "b")):
        r = run("diagnose", tmp_path / f"{name}.csv", "--problem", NPS, "--out", tmp_path / out,
                "--json", tmp_path / f"{out}.json")
        assert r.exit_code == 0, r.output
    a, b = (json.loads((tmp_path / f"{x}.json").read_text()) for x in "ab")
    assert a["verdict_kind"] == b["verdict_kind"] == "nominal"
    assert b["estimated"]["toss_start_s"] - a["estimated"]["toss_start_s"] == pytest.approx(offset, abs=1e-6)
