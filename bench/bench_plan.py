"""Bench: time per verified plan (solve, command, verification, servo family), cold and warm.

Targets on this 2-core machine (issue 14): at most 0.15 s per cold plan after start-up (the
CasADi functions and the collocation problem of the problem file built once), at most
0.07 s per plan warm-started from a neighbour, and at most 1.5 s for the whole `hopplan plan`
process (start-up, imports, the plan, its files and figures; timed as bench/bench_cli.py
times it, best of `--repeat` runs), 1.0 s in issue 13. The whole process is timed with the
solver loaded compiled from the user's cache (hopplan.plan.compiled: a problem's later plans)
and with the cache off (its first plan). The plans in this process use the cache as the
environment has it (the header says which). Wall and CPU times are printed (the machine is shared),
and each plan's servo-family spread (worst speed and direction miss).

Run: python bench/bench_plan.py [--repeat N]
"""

from __future__ import annotations

import argparse
import math
import os
import shutil
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

from bench_cli import NO_CACHE, best, conditions, hopplan

from hopplan.model import HopModel
from hopplan.plan import Plan, Target, compiled, plan
from hopplan.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
# problem file -> (direction [deg], speed [m/s], start angle [deg] or None) targets planned cold
COLD = {
    "nps_fss_s3.toml": [(67, 0.02, 90), (-143, 0.015, 90), (-128, 0.05, 90), (-23, 0.05, None), (12, 0.05, None),
                        (-60, 0.05, None)],
    "ames_irg_s3.toml": [(-23, 0.02, -20), (-53, 0.05, None), (127, 0.02, None), (7, 0.05, None)],
}
# a walk of neighbouring targets, each planned warm from the one before
WALK = {"nps_fss_s3.toml": ((-23, 0.05, None), 1.0, 0.001), "ames_irg_s3.toml": ((-23, 0.02, -20), -0.3, 0.0005)}
WALK_STEPS = 10
PROCESS_TARGETS_S = (1.5, 1.0)  # issue 14's, issue 13's
PROCESS_CASE = ("--direction", "-127.5", "--speed", "0.035", "--start-angle", "90")  # bench_cli's plan case


def timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def row(label: str, p: Plan, wall: float, cpu: float) -> str:
    t, r = p.timings_s, p.robustness
    return (f"  {label:<30} solve {t['solve']:.3f}  command {t['command']:.4f}  verify {t['verify']:.3f}  "
            f"family {t['family']:.3f}  total {wall:.3f} s (cpu {cpu:.3f} s)  {p.iterations:3d} it  "
            f"{p.verifications} sim  spread {100 * r.worst_speed_frac:.2f} % {r.worst_direction_deg:.2f} deg")


def load() -> str:
    """The machine's load average (1, 5, 15 min): the machine is shared, read the times with it."""
    return ", ".join(f"{x:.1f}" for x in os.getloadavg())


def whole_process(repeat: int) -> str:
    """The whole `hopplan plan` process on the NPS problem against the targets: as later plans of a
    problem run (the solver loaded compiled, hopplan.plan.compiled) and as its first (solver built)."""
    out = Path(tempfile.mkdtemp(prefix="bench_plan_"))
    argv = [*hopplan(), "plan", "problems/nps_fss_s3.toml", *PROCESS_CASE, "--out", str(out / "p")]
    lines = []
    try:
        for label, env in (("solver compiled", None), ("solver built, as a problem's first plan", NO_CACHE)):
            wall, cpu = best(argv, repeat, env)
            verdicts = ", ".join(f"{s} s: {'met' if wall <= s else 'NOT MET'}" for s in PROCESS_TARGETS_S)
            lines.append(f"whole process ({label}): hopplan plan nps_fss_s3.toml {' '.join(PROCESS_CASE)}: "
                         f"{wall:.3f} s wall, {cpu:.3f} s cpu (best of {repeat}; cpu includes the figure worker); "
                         f"targets {verdicts}")
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs of the whole process; the best counts (default 5)")
    args = ap.parse_args()
    print(f"{conditions()}; load average at start: {load()}; compiled solvers: {compiled.folder() or 'off'}")
    for name, cases in COLD.items():
        model = HopModel(load_problem(ROOT / "problems" / name))
        print(f"{name}")
        d, s, a = cases[0]
        start = None if a is None else math.radians(a)
        first, wall, cpu = timed(partial(plan, model, Target.from_degrees(d, s), start_rad=start))
        print(row("first plan (incl. start-up)", first, wall, cpu))
        # Start-up done for both start modes: build the other one too.
        plan(model, Target.from_degrees(*cases[-1][:2]),
             start_rad=None if cases[-1][2] is None else math.radians(cases[-1][2]))
        walls, cpus = [], []
        for d, s, a in cases:
            start = None if a is None else math.radians(a)
            p, wall, cpu = timed(partial(plan, model, Target.from_degrees(d, s), start_rad=start))
            walls.append(wall)
            cpus.append(cpu)
            print(row(f"cold {d:+4d} deg {s:.3f} m/s SA {a}", p, wall, cpu))
        print(f"  cold after start-up: median {statistics.median(walls):.3f} s, max {max(walls):.3f} s "
              f"(cpu median {statistics.median(cpus):.3f} s, max {max(cpus):.3f} s)")

        (d, s, a), step_deg, step_speed = WALK[name]
        start = None if a is None else math.radians(a)
        prev = plan(model, Target.from_degrees(d, s), start_rad=start)
        walls, cpus = [], []
        for k in range(1, WALK_STEPS + 1):
            target = Target.from_degrees(d + k * step_deg, s + k * step_speed)
            p, wall, cpu = timed(partial(plan, model, target, start_rad=start, warm=prev))
            walls.append(wall)
            cpus.append(cpu)
            print(row(f"warm {math.degrees(target.direction_rad):+7.2f} deg {target.speed_m_s:.4f} m/s",
                      p, wall, cpu))
            prev = p
        print(f"  warm neighbours: median {statistics.median(walls):.3f} s, max {max(walls):.3f} s "
              f"(cpu median {statistics.median(cpus):.3f} s, max {max(cpus):.3f} s)")
    print(whole_process(args.repeat))
    print(f"load average at the end: {load()}")


if __name__ == "__main__":
    main()
