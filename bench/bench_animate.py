"""Bench: what `--animate` adds to a hop's files, and how fast `hopplan import` reads a testbed run.

No target is set by the issue beyond "--animate stays quick": the figure printed is
the time of animate_hop on a full simulated hop (20 s at 100 Hz, 2000 samples) and of
animate_compare on two of them, and the size of the GIF written. Import is timed on
a 20 s Motive export of two rigid bodies at 120 Hz written from the same hop.

Run: python bench/bench_animate.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from hopplan.commands import default_command
from hopplan.figures.animate import animate_compare, animate_hop
from hopplan.io.importers import import_sources
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def motive_export(path: Path, cols: dict[str, np.ndarray]) -> None:
    """The hop's body poses as a Motive export (quaternions, metres, z up) at 120 Hz."""
    t = np.arange(0.0, cols["t"][-1], 1 / 120)
    row0 = "Format Version,1.23,Rotation Type,Quaternion,Length Units,Meters"
    types, names, kinds, axes, data = ",Type", ",Name", ",", "Frame,Time (Seconds)", [np.arange(len(t)), t]
    for v in ("ab1", "ab2"):
        theta = np.interp(t, cols["t"], cols[f"{v}_theta"])
        q = Rotation.from_euler("z", theta[:, None]).as_quat()
        xyz = [np.interp(t, cols["t"], cols[f"{v}_{a}"]) for a in "xy"] + [0 * t]
        data += [*q.T, *xyz]
        types += ",Rigid Body" * 7
        names += f",{v}" * 7
        kinds += ",Rotation" * 4 + ",Position" * 3
        axes += ",X,Y,Z,W,X,Y,Z"
    rows = "\n".join(",".join(f"{x:.9g}" for x in r) for r in np.column_stack(data))
    path.write_text("\n".join([row0, "", types, names, ",ID" + ",1" * 14, kinds, axes, rows]) + "\n")


def main() -> None:
    """Time animate_hop and animate_compare on a simulated hop, and hopplan import on a Motive export."""
    problem = load_problem(ROOT / "problems/nps_fss_s3.toml")
    cmd = default_command(problem)
    model = HopModel(problem)
    hop = simulate(model, cmd)
    cols, release = hop.columns, hop.release.time_s
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        animate_hop(model, cols, out / "warm.gif", title="warm-up", release_time_s=release)  # imports
        t0 = time.perf_counter()
        gif = animate_hop(model, cols, out / "hop.gif", title="bench", release_time_s=release)
        t1 = time.perf_counter()
        animate_compare(model, cols, cols, out / "cmp.gif", title="bench", release_time_s=release)
        t2 = time.perf_counter()
        print(f"animate_hop, {len(cols['t'])} samples: {t1 - t0:.2f} s, GIF {gif.stat().st_size / 1e3:.0f} kB")
        print(f"animate_compare, two panels: {t2 - t1:.2f} s")
        take = out / "take.csv"
        motive_export(take, cols)
        t3 = time.perf_counter()
        imported = import_sources([take], problem, ab1="ab1", ab2="ab2", start_angle_rad=cmd.start_rad,
                                  release_angle_rad=cmd.release_rad)
        t4 = time.perf_counter()
        err = np.nanmax(np.abs(imported.columns["ab1_x"] - np.interp(imported.columns["t"], cols["t"],
                                                                      cols["ab1_x"])))
        print(f"import of a {take.stat().st_size / 1e6:.1f} MB Motive export ({len(imported.columns['t'])} "
              f"frames): {t4 - t3:.2f} s (AB1 x matches the hop to {err:.1e} m)")


if __name__ == "__main__":
    main()
