"""Motion-capture glitches (`diagnose.glitches`): single samples far off their neighbours are left
out before the diagnosis; clean recordings, and a q6 ringing near the sampling rate, lose nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hopplan.diagnose.effects import parse
from hopplan.diagnose.glitches import without_glitches
from hopplan.diagnose.prepare import NOISE_FLOOR
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import POSE_COLUMNS, Recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem
from tests.conftest import NPS, run


def _recording(specs: tuple[str, ...], seed: int) -> Recording:
    model = HopModel(load_problem(NPS))
    cols, meta = synthesize(model, [parse(x, model) for x in specs], seed, duration_s=6.0)
    return Recording(meta, cols)


def _spiked(rec: Recording, seed: int) -> tuple[Recording, dict[str, np.ndarray]]:
    """The recording with 3 glitches (5-50 mm, 0.1-0.5 rad, either sign) in each pose channel."""
    rng = np.random.default_rng(seed)
    cols, where = dict(rec.columns), {}
    for c in POSE_COLUMNS:
        where[c] = np.sort(rng.choice(np.arange(10, rec.t.size - 10, 10), 3, replace=False))
        size = rng.uniform(0.005, 0.05, 3) if c[-1] in "xy" else rng.uniform(0.1, 0.5, 3)
        cols[c] = cols[c].copy()
        cols[c][where[c]] += size * rng.choice([-1.0, 1.0], 3)
    return Recording(rec.meta, cols), where


@pytest.mark.parametrize("specs", [(), ("table_tilt=ax:0.002,ay:-0.001",), ("release_impulse=jx:0.02,jy:-0.01",),
                                   ("coupling_compliance=k:2000,c:0.5",)])
def test_a_clean_recording_loses_no_sample(specs: tuple[str, ...]) -> None:
    """Nominal, a tilt, a kick at the release, and a stiff q6 spring ringing at about 90 Hz (above
    the 50 Hz the 100 Hz mocap resolves): nothing is taken out."""
    rec = _recording(specs, 3)
    cleaned, notes = without_glitches(rec, NOISE_FLOOR)
    assert notes == []
    for c in POSE_COLUMNS:
        assert np.array_equal(np.isnan(cleaned.columns[c]), np.isnan(rec.columns[c]))


def test_glitches_are_found_and_nothing_else() -> None:
    rec, where = _spiked(_recording(("table_tilt=ax:0.002,ay:-0.001",), 4), 4)
    cleaned, notes = without_glitches(rec, NOISE_FLOOR)
    assert len(notes) == len(POSE_COLUMNS) and all("3 sample(s) left out" in n for n in notes)
    for c in POSE_COLUMNS:
        assert np.array_equal(np.flatnonzero(np.isnan(cleaned.columns[c])), where[c]), c


def test_a_recording_with_glitches_is_diagnosed_as_without_them(tmp_path: Path) -> None:
    """Through the CLI: the tilt is named, and the report says which samples were left out."""
    clean = _recording(("table_tilt=ax:0.002,ay:-0.001",), 5)
    rec, _ = _spiked(clean, 5)
    path = tmp_path / "glitchy.csv"
    write_recording(path, rec.columns, rec.meta)
    r = run("diagnose", path, "--problem", NPS, "--out", tmp_path / "o")
    assert r.exit_code == 0, r.output
    assert "The recording shows table_tilt" in r.output and "motion-capture glitches" in r.output
