"""Sweep throughput: N release angles from one start angle, on every local core (and on Dask).

Target (issue 4): 200 release angles in --mode servo in under 5 s on the 2-core CI machine.

    python bench/bench_sweep.py                 # NPS, SA 90 deg, 200 release angles, servo mode
    python bench/bench_sweep.py --dask          # also on a 2-process Dask LocalCluster
    python bench/bench_sweep.py --spacing 0.25  # 200 release angles from 85 to 35.25 deg (the paper's range)
    python bench/bench_sweep.py --mode max --angles 100
"""

from __future__ import annotations

import argparse
import math
import os
import resource
import time
from pathlib import Path

from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.sweep import PairFlyer, grid, run_sweep

ROOT = Path(__file__).resolve().parents[1]
TARGET_S = 5.0  # for 200 release angles in servo mode


LOAD = os.getloadavg()


def _cpu_s() -> float:
    """CPU seconds of this process and its finished children (the pool's workers)."""
    own, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problem", default=str(ROOT / "problems" / "nps_fss_s3.toml"))
    ap.add_argument("--start-angle", type=float, default=90.0, help="[deg]")
    ap.add_argument("--angles", type=int, default=200, help="release angles, from 5 deg below the start down")
    ap.add_argument("--spacing", type=float, default=1.0, help="between release angles [deg]")
    ap.add_argument("--mode", default="servo", choices=("servo", "max"))
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--dask", action="store_true", help="also run on a Dask LocalCluster")
    args = ap.parse_args()

    problem = load_problem(args.problem)
    flyer = PairFlyer(HopModel(problem), args.mode)
    start = math.radians(args.start_angle)
    releases = [start - math.radians(5.0 + k * args.spacing) for k in range(args.angles)]
    points = grid([start], releases)
    print(f"{problem.name}: SA {args.start_angle:g} deg, {len(points)} release angles "
          f"{math.degrees(releases[0]):g} to {math.degrees(releases[-1]):g} deg, {args.mode} mode, "
          f"{os.cpu_count()} cores")

    t0 = time.perf_counter()
    serial = run_sweep(flyer, points[:5], workers=1)
    per_toss = (time.perf_counter() - t0) / 5
    print(f"one row, serial:          {per_toss * 1e3:8.1f} ms")

    cpu0 = _cpu_s()
    t0 = time.perf_counter()
    rows = run_sweep(flyer, points, workers=args.workers)
    wall = time.perf_counter() - t0
    cpu = _cpu_s() - cpu0
    failed = sum(not r.ok for r in rows)
    tosses = [r.release.time_s for r in rows if r.ok]
    print(f"local, {args.workers} workers:       {wall:8.2f} s  {len(rows) / wall:7.1f} rows/s  "
          f"({failed} rows failed; simulated tosses {min(tosses):.2f} to {max(tosses):.2f} s long, "
          f"mean {sum(tosses) / len(tosses):.2f} s)")
    assert [r.columns() for r in rows[:5]] == [r.columns() for r in serial], "parallel rows differ"
    print(f"CPU time of the sweep:    {cpu:8.2f} s  ({cpu / len(rows) * 1e3:.1f} ms per row; "
          f"load average {LOAD[0]:.2f} before the run: other work on this machine shares its cores)")
    if args.mode == "servo" and len(points) == 200:
        verdict = "meets" if wall < TARGET_S else "MISSES"
        print(f"target: 200 release angles in under {TARGET_S:g} s: {verdict} it ({wall:.2f} s)")

    if args.dask:
        from distributed import LocalCluster

        with LocalCluster(n_workers=args.workers, threads_per_worker=1, dashboard_address=None) as cluster:
            run_sweep(flyer, points[:args.workers], scheduler=cluster.scheduler_address)  # warm the workers
            t0 = time.perf_counter()
            on_dask = run_sweep(flyer, points, scheduler=cluster.scheduler_address)
            wall = time.perf_counter() - t0
        same = [r.columns() for r in on_dask] == [r.columns() for r in rows]
        print(f"dask, {args.workers} worker processes: {wall:8.2f} s  {len(rows) / wall:7.1f} rows/s  "
              f"(rows identical to local: {same})")


if __name__ == "__main__":
    main()
