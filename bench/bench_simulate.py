"""Bench: CPU time of one 20 s hop at 100 Hz output, per servo model (target: under 0.2 s).

Run: python bench/bench_simulate.py
"""

from __future__ import annotations

import math
import time
from functools import partial
from pathlib import Path

from hopplan.commands import default_command
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.servo import make_servo
from hopplan.simulate import launch, simulate

ROOT = Path(__file__).resolve().parents[1]
REPEAT = 5


def cpu_seconds(fn) -> float:
    """Best CPU time of REPEAT calls (after one warm-up call)."""
    fn()
    best = math.inf
    for _ in range(REPEAT):
        t0 = time.process_time()
        fn()
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    """Print the CPU time of a 20 s hop and of the launch alone, per problem and servo model."""
    print(f"{'problem':<12} {'servo':<14} {'simulate 20 s @ 100 Hz':>24} {'launch only':>12}")
    for name in ("nps_fss_s3", "ames_irg_s3"):
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        command, model = default_command(problem), HopModel(problem)
        for servo_name in ("ideal", "rate_loop", "position_loop"):
            servo = make_servo(problem, servo_name)
            full = cpu_seconds(partial(simulate, model, command, servo=servo, duration_s=20.0, output_rate_hz=100.0))
            toss = cpu_seconds(partial(launch, model, command, servo=servo))
            flag = "ok" if full < 0.2 else "OVER 0.2 s"
            print(f"{name:<12} {servo_name:<14} {full * 1e3:>19.1f} ms {flag:<3} {toss * 1e3:>9.1f} ms")


if __name__ == "__main__":
    main()
