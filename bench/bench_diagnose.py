"""Bench: diagnose a 20 s recording with every candidate (target, issue 10: at most 10 s on 2 cores).

coupling_compliance is fitted only where AB2's heading asks for it (a ringing ODE, integrated by
CVODES, per evaluation, started by a scan): its line shows what such a recording costs; the last
line is a recording with two effects (the forward search's pairs).

python bench/bench_diagnose.py  -> prints the wall and CPU time of prepare + all fits + pair search
(CPU time too, because other work on a shared machine stretches the wall time).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from hopplan.diagnose import diagnose
from hopplan.diagnose.study import PROBLEM, draw
from hopplan.diagnose.synth import synthesize
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem


def main() -> None:
    import numpy as np

    model = HopModel(load_problem(PROBLEM))
    for name in ("nominal", "table_tilt", "servo_slowdown", "coupling_compliance", "table_tilt+drag"):
        rng = np.random.default_rng(7)
        effects = [e for part in name.split("+") for e in draw(part, rng, model)]
        cols, meta = synthesize(model, effects, 7, duration_s=20.0)
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "run.csv"
            write_recording(path, cols, meta)
            rec = read_recording(path)
            t0, c0 = time.perf_counter(), time.process_time()
            d = diagnose(rec, model)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        n_fits = 1 + len(d.singles) + len(d.pairs)
        print(f"{name:<20} {rec.t[-1]:5.1f} s recording: diagnosed in {wall:6.2f} s wall, {cpu:6.2f} s CPU "
              f"({n_fits} fits; named: {', '.join(d.named) or 'nothing'})")


if __name__ == "__main__":
    main()
