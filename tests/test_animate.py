"""Hop animations: the GIF a user gets from `simulate --animate`, comparisons, MP4 through ffmpeg."""

from __future__ import annotations

import stat
from pathlib import Path

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image
from typer.testing import CliRunner

from hopplan.cli import build_app
from hopplan.errors import InputError
from hopplan.figures import animate
from hopplan.figures.hop import COLORS
from hopplan.io.recording import read_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems/nps_fss_s3.toml"


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    result = CliRunner().invoke(build_app(), ["simulate", str(PROBLEM), "--animate", "--duration", "3",
                                              "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert str(out / "hop.gif") in result.output
    return out


def frames(path: Path) -> list[np.ndarray]:
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")).astype(int))
    return out


def has_colour(frame: np.ndarray, name: str, tol: int = 40) -> bool:
    rgb = np.array(to_rgb(COLORS[name])) * 255
    return bool(np.any(np.all(np.abs(frame - rgb) < tol, axis=-1)))


def test_simulate_animate_writes_a_moving_gif_of_both_vehicles(simulated) -> None:
    path = simulated / "hop.gif"
    im = Image.open(path)
    assert im.format == "GIF"
    assert im.info["duration"] == pytest.approx(1000 / animate.FPS, abs=10)  # GIF keeps centiseconds
    shots = frames(path)
    assert len(shots) == animate.MAX_FRAMES
    for name in ("L1", "L2", "L3", "L4"):  # both bodies and both arms are drawn
        assert has_colour(shots[0], name), name
    assert np.any(shots[0] != shots[-1])  # they move
    assert not list(simulated.glob(".*part*"))  # no temporary file left


def test_frames_slow_the_toss_and_hit_the_release() -> None:
    times = animate.frame_times(0.0, 20.0, 0.866)
    assert len(times) == animate.MAX_FRAMES
    assert np.all(np.diff(times) > 0)
    assert times[0] == 0.0 and times[-1] == 20.0
    assert 0.866 in times
    toss = times[times <= 0.866]
    assert len(toss) == animate.MAX_FRAMES // 4  # a quarter of the frames for 4 % of the time
    assert "toss played at" in animate.speed_label(times, 0.866)
    even = animate.frame_times(0.0, 2.0, None)
    np.testing.assert_allclose(np.diff(even), 2.0 / (animate.MAX_FRAMES - 1))


def test_compare_is_side_by_side_and_copes_with_dropped_samples(simulated, tmp_path) -> None:
    model = HopModel(load_problem(PROBLEM))
    rec = read_recording(simulated / "trajectory.csv")
    recorded = {k: v.copy() for k, v in rec.columns.items() if k in ("t", "ab1_x", "ab1_y", "ab1_theta", "ab2_x",
                                                                     "ab2_y", "ab2_theta", "q4")}
    recorded["ab2_x"][5:40] = np.nan  # an occlusion
    recorded["q4"][:] = np.nan  # no joint telemetry at all: bodies only
    single = animate.animate_hop(model, rec.columns, tmp_path / "one.gif", title="one",
                                 release_time_s=rec.release_time_s)
    both = animate.animate_compare(model, recorded, rec.columns, tmp_path / "cmp.gif", title="cmp",
                                   release_time_s=rec.release_time_s)
    w1, h1 = Image.open(single).size
    w2, h2 = Image.open(both).size
    assert h2 == h1 and w2 == pytest.approx(2 * w1, rel=0.02)
    first = frames(both)[0]
    left, right = first[:, : w2 // 2], first[:, w2 // 2:]
    assert has_colour(right, "L2") and has_colour(right, "L3")  # the model has its arms
    assert has_colour(left, "L1") and has_colour(left, "L4")  # the recording has its bodies
    # ...and no arms, since it has no joint angle (the legend shows only what is drawn)
    assert not has_colour(left, "L2", tol=25) and not has_colour(left, "L3", tol=25)


def test_bad_suffix_is_refused_and_nothing_written(simulated, tmp_path) -> None:
    rec = read_recording(simulated / "trajectory.csv")
    with pytest.raises(InputError, match=r"hop\.png: an animation is written as \.gif or \.mp4"):
        animate.animate_hop(HopModel(load_problem(PROBLEM)), rec.columns, tmp_path / "hop.png", title="x",
                            release_time_s=None)
    assert not list(tmp_path.iterdir())


def test_mp4_goes_through_ffmpeg_or_falls_back_to_gif(simulated, tmp_path, monkeypatch) -> None:
    model, rec = HopModel(load_problem(PROBLEM)), read_recording(simulated / "trajectory.csv")
    import matplotlib

    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(tmp_path / "no-ffmpeg-here"))
    fallback = animate.animate_hop(model, rec.columns, tmp_path / "hop.mp4", title="x", release_time_s=None)
    assert fallback == tmp_path / "hop.gif" and Image.open(fallback).format == "GIF"

    # A stand-in ffmpeg that stores the raw RGBA frames it is piped, to count them.
    fake = tmp_path / "bin" / "ffmpeg"
    fake.parent.mkdir()
    fake.write_text('#!/bin/sh\nfor last in "$@"; do :; done\ncat > "$last"\n')
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setitem(matplotlib.rcParams, "animation.ffmpeg_path", str(fake))
    out = animate.animate_hop(model, rec.columns, tmp_path / "hop.mp4", title="x", release_time_s=None)
    assert out == tmp_path / "hop.mp4"
    size = out.stat().st_size
    per_frame = size // animate.MAX_FRAMES
    assert size == per_frame * animate.MAX_FRAMES and per_frame % 4 == 0
    w, h = Image.open(tmp_path / "hop.gif").size  # the GIF written above: same figure
    assert abs(per_frame // 4 - w * h) <= 2 * (w + h)  # h264 evens the frame size
