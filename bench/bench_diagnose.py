"""Bench: diagnose a 20 s recording with every candidate (target, issue 10: at most 10 s on 2 cores).

coupling_compliance is fitted only where AB2's heading asks for it (a ringing ODE, integrated by
CVODES, per evaluation, started by a scan): its line shows what such a recording costs; it is also
fitted beside a named release delay or impulse (its look-alikes). The last two lines have two and
three effects (the forward search's pairs and its step beyond them). Each recording is also
diagnosed by the whole `hopplan diagnose` process (start to exit: imports, the diagnosis, figures,
report), what a user waits for. With `--engine mujoco` the recordings are flown in the independent
MuJoCo engine instead (the validation extra; servo_slowdown, which that engine's PD servo cannot
show, replaced by other PD gains, which must name nothing), measured with the MuJoCo study's drawn
testbed artefacts (`engines.study.draw_measurement`): what a recording from outside hopplan costs.

python bench/bench_diagnose.py [--workers N] [--engine mujoco] -> per recording the wall time of prepare + all fits +
search (in this process) and of the whole process, each with its CPU time (this process's or the
command's, its fit workers' included: other work on a shared machine stretches the wall time, not
the CPU time), the peak memory of the command, and whether each wall time meets the target.
"""

from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

from bench_cli import conditions, hopplan, run_usage

from hopplan.diagnose import diagnose
from hopplan.diagnose.study import PROBLEM, draw
from hopplan.diagnose.synth import synthesize
from hopplan.diagnose.workers import available_cores
from hopplan.io.recording import read_recording, write_recording
from hopplan.model import HopModel
from hopplan.problem import load_problem

TARGET_S = 10.0  # issue 10: a 20 s recording diagnosed in at most this long (wall) on 2 cores
CASES = ("nominal", "table_tilt", "servo_slowdown", "coupling_compliance", "release_delay", "release_impulse",
         "mass_error", "table_tilt+drag", "table_tilt+mass_error+release_delay")
SEED = 7  # of the effects' draws, the measurement and its noise


def _recording(engine: str, name: str, model: HopModel) -> tuple[dict, dict]:
    """Columns and header of a 20 s recording of case `name` flown in `engine`."""
    import numpy as np

    rng = np.random.default_rng(SEED)
    if engine == "hopplan":
        effects = [e for part in name.split("+") for e in draw(part, rng, model)]
        return synthesize(model, effects, SEED, duration_s=20.0)
    from hopplan.engines import mujoco, study

    effects = [e for part in name.split("+") for e in study.draw_effects(part, rng, model)]
    return mujoco.synthesize(model, effects, SEED, duration_s=20.0, measurement=study.draw_measurement(rng))


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the fit workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _process(argv: list[str]) -> tuple[float, float, float]:
    """Wall and CPU seconds of the whole command (its fit workers' CPU included), and the peak
    memory [GB] of the command or of its largest worker."""
    wall, usage = run_usage(argv)
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss / 1e6  # ru_maxrss: kB on Linux


def _verdict(wall: float) -> str:
    return "meets the target" if wall <= TARGET_S else f"MISSES the {TARGET_S:g} s target"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None, help="fit processes (default: every core, here "
                                                              f"{available_cores()})")
    ap.add_argument("--engine", choices=("hopplan", "mujoco"), default="hopplan",
                    help="the engine the recordings are flown in (mujoco: the validation extra)")
    a = ap.parse_args()
    print(f"{conditions()}; fit workers {a.workers or available_cores()}; recordings flown in {a.engine}")
    model = HopModel(load_problem(PROBLEM))
    met = True
    with tempfile.TemporaryDirectory() as tmp:
        cases = CASES if a.engine == "hopplan" else tuple(c.replace("servo_slowdown", "servo_gains") for c in CASES)
        for i, name in enumerate(cases):
            cols, meta = _recording(a.engine, name, model)
            path = Path(tmp) / f"run{i}.csv"
            write_recording(path, cols, meta)
            rec = read_recording(path)
            t0, c0 = time.perf_counter(), _cpu()
            d = diagnose(rec, model, workers=a.workers)
            wall, cpu = time.perf_counter() - t0, _cpu() - c0
            met &= wall <= TARGET_S
            n_fits = 1 + len(d.singles) + len(d.combos)
            print(f"{name:<36} {rec.t[-1]:5.1f} s recording: diagnosed in {wall:6.2f} s wall, {cpu:6.2f} s CPU "
                  f"({n_fits} fits; named: {', '.join(d.named) or 'nothing'}): {_verdict(wall)}", flush=True)
            argv = [*hopplan(), "diagnose", str(path), "--problem", str(PROBLEM), "--out", str(Path(tmp) / f"out{i}")]
            wall, cpu, peak = _process(argv)
            met &= wall <= TARGET_S
            print(f"{'  the whole hopplan diagnose process':<36} {'':24}{wall:6.2f} s wall, {cpu:6.2f} s CPU (peak "
                  f"{peak:.2f} GB in one process, figures included): {_verdict(wall)}", flush=True)
    print(f"issue 10's target ({TARGET_S:g} s for a 20 s recording, wall): {'met' if met else 'NOT met'} on every "
          f"line; at the end: {conditions()}")


if __name__ == "__main__":
    main()
