"""Motion-capture glitches: single samples far off their neighbours (a marker swapped or a
reflection taken for one), left out before the diagnosis as if dropped.

Each pose sample is compared with the median of the nine lines through one of the three samples
before it and one of the three after it, read at its time: a smooth motion (a line, or a gentle
curve over seven samples) is followed, and a glitch among the neighbours moves only the lines
through it, not their median. A sample is a glitch where it is off that median by more than
GLITCH_Z times the local spread (1.4826 times the median such distance over the SPREAD_WINDOW
samples around it, at least half the channel's and the floor a noise-free channel's noise is
taken at). A q6 ringing near the sampling rate makes its own spread large and is kept; Gaussian
noise passes the test with odds below 1e-20 a sample, so a clean recording loses nothing. One
glitch, or two in a row, is found; three or more in a row move most of the lines and stay in. The
first and last three samples are never taken out.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from hopplan.io.recording import POSE_COLUMNS, Recording

NEIGHBOURS = 3  # samples each side: the lines through them (a glitch among them moves a third of the lines)
SPREAD_WINDOW = 25  # samples: the local spread
GLITCH_Z = 10.0  # spreads off that median: a glitch
LOCAL_LEAST = 0.5  # a local spread is taken as at least this share of the channel's (a mocap's noise is
#                   not white everywhere: on MuJoCo a few samples in a row can lie on a line)


def without_glitches(recording: Recording, floor: dict[str, float]) -> tuple[Recording, list[str]]:
    """The recording with each pose channel's glitches dropped (NaN), and a note per channel that
    had any (how many, the largest, and when); `floor`: the least spread taken, by unit ("m", "rad")."""
    columns, notes = dict(recording.columns), []
    for c in POSE_COLUMNS:
        x = recording.columns[c]
        ok = np.flatnonzero(np.isfinite(x))
        if ok.size < SPREAD_WINDOW:
            continue
        off = _off_the_lines(recording.t[ok], x[ok])
        unit = "rad" if c.endswith("theta") else "m"
        size = 1.4826 * np.abs(off)
        spread = np.maximum(_running_median(size, SPREAD_WINDOW),
                            max(LOCAL_LEAST * float(np.nanmedian(size)), floor[unit]))
        bad = np.abs(np.nan_to_num(off)) > GLITCH_Z * spread
        if not np.any(bad):
            continue
        cleaned = x.copy()
        cleaned[ok[bad]] = np.nan
        columns[c] = cleaned
        worst = float(np.max(np.abs(off[bad])))
        shown = f"{worst * 1e3:.3g} mm" if unit == "m" else f"{np.degrees(worst):.3g} deg"
        times = recording.t[ok[bad]]
        notes.append(f"{c}: {int(bad.sum())} sample(s) left out as motion-capture glitches (up to {shown} off "
                     f"their neighbours, more than {GLITCH_Z:g} times the local spread; at "
                     + ", ".join(f"{s:.3f}" for s in times[:5]) + (" ..." if times.size > 5 else "") + " s)")
    return dataclasses.replace(recording, columns=columns), notes


def _off_the_lines(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Each sample's distance from the median of the lines through one of its NEIGHBOURS before
    and one after it, at its time (NaN at the ends)."""
    k, n = NEIGHBOURS, y.size
    i = np.arange(k, n - k)
    lines = [y[i - a] + (t[i] - t[i - a]) / (t[i + b] - t[i - a]) * (y[i + b] - y[i - a])
             for a in range(1, k + 1) for b in range(1, k + 1)]
    off = np.full(n, np.nan)
    off[i] = y[i] - np.median(np.vstack(lines), axis=0)
    return off


def _running_median(y: np.ndarray, window: int) -> np.ndarray:
    """The median of the finite values among the `window` samples centred on each."""
    half = window // 2
    padded = np.concatenate([np.full(half, np.nan), y, np.full(half, np.nan)])
    return np.nanmedian(sliding_window_view(padded, window), axis=1)
