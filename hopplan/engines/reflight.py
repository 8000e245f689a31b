"""Plans re-flown in the MuJoCo engine: a plan's commands.csv through servos it was not checked on.

`hopplan plan` checks each plan in hopplan's own simulator on a family of servos. This flies
the written commands.csv, as a servo interface would get it, in the independent MuJoCo engine
(`engines.mujoco`: maximal coordinates, a weld for the grasp, its own PD loop) with TRACKERS:
the problem's position loop at other gains than the family's (a near-ideal stiff loop, a
stiffer and a softer one) and at its own, each clipped by the torque-speed line. The setpoints
are read from the file (`commands.read_commands_csv`: interpolated between its rows), the
gripper is commanded open at the file's first gripper_open row, and the vehicles part
[gripper] latency_s later; AB1's launch is compared with the plan's target.

    python -m hopplan.engines.reflight OUT.md PROBLEM.toml:PLAN_DIR...
"""

from __future__ import annotations

import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopplan.commands import read_commands_csv
from hopplan.engines import mujoco as mj
from hopplan.errors import InputError
from hopplan.io.output import atomic_path
from hopplan.model import HopModel
from hopplan.plan.target import Target, misses
from hopplan.problem import load_problem

# tracker -> factor on the problem's position-loop gains (kp and kd together); the family the
# planner checks is 0.4x, 1x, 2.5x and the ideal servo, so 10x, 2x and 0.5x are servos it never saw
TRACKERS = {"near-ideal PD (x10)": 10.0, "stiffer PD (x2)": 2.0, "softer PD (x0.5)": 0.5, "own PD (x1)": 1.0}
AFTER_SEPARATION_S = 0.05  # each flight runs this long past the separation


@dataclass(frozen=True)
class Reflight:
    """One plan flown by each tracker: its target and each tracker's (speed error [fraction],
    direction error [deg])."""

    name: str
    problem: str
    target: Target
    start: str  # "90 deg" or "free (-62 deg)"
    misses: dict[str, tuple[float, float]]


def reflight(problem_path: Path, plan_dir: Path) -> Reflight:
    """Fly `plan_dir`'s commands.csv with every tracker, in the MuJoCo engine."""
    try:
        j = json.loads((plan_dir / "plan.json").read_text())
        target = Target.from_degrees(j["target"]["direction_deg"], j["target"]["speed"])
        start = f"{j['start_angle_deg']:.0f} deg"
        if j["start_angle_chosen"]:
            start = f"free ({start})"
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(f"{plan_dir / 'plan.json'}: not a plan.json of hopplan plan ({exc})") from None
    problem = load_problem(problem_path)
    if j.get("problem") != problem.name:
        raise InputError(f"{plan_dir / 'plan.json'}: planned for {j.get('problem')!r}, not {problem.name!r}")
    model = HopModel(problem)
    command = read_commands_csv(plan_dir / "commands.csv")
    loop = problem.servo.position_loop
    until = command.gripper_open_s + problem.gripper.latency_s + AFTER_SEPARATION_S
    out = {}
    for name, gain in TRACKERS.items():
        world = mj.World(gains=(gain * loop.kp_n_m_rad, gain * loop.kd_n_m_s_rad))
        flight = mj.fly(model, command, world, duration_s=until, open_time_s=command.gripper_open_s)
        out[name] = misses(target, np.array(flight.ab1.velocity_m_s))
    return Reflight(plan_dir.name, problem.name, target, start, out)


def table(rows: list[Reflight], speed_tol: float, direction_tol: float) -> str:
    """The markdown page: one row per plan, each tracker's speed and direction miss."""
    head = ["plan", "target", "start", *list(TRACKERS)]
    lines = [
        "# Plans re-flown in MuJoCo",
        "",
        "Each plan's commands.csv (results/plan) flown in the independent MuJoCo engine "
        "(hopplan/engines/mujoco.py) by PD trackers clipped by the servo's torque-speed line: the "
        "problem's position loop at 10x, 2x and 0.5x its gains (servos the planner's family, ideal and "
        "0.4x, 1x, 2.5x, never saw) and at its own. The setpoints are the file's rows interpolated, the "
        "gripper opens at its first gripper_open row, the vehicles part [gripper] latency_s later. "
        "Each cell: AB1's launch speed error [% of the target speed] and direction error [deg] against the "
        "plan's target.",
        "",
        f"Worst over all plans and trackers: {_worst(rows)} (the planner's family tolerance: "
        f"{100 * speed_tol:g} % and {direction_tol:g} deg).",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in rows:
        cells = [f"{100 * s:+.3f} %, {d:+.3f} deg" for s, d in r.misses.values()]
        lines.append(f"| {r.name} ({r.problem}) | {math.degrees(r.target.direction_rad):.1f} deg, "
                     f"{r.target.speed_m_s:g} m/s | {r.start} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _worst(rows: list[Reflight]) -> str:
    speed = max(abs(s) for r in rows for s, _ in r.misses.values())
    direction = max(abs(d) for r in rows for _, d in r.misses.values())
    return f"{100 * speed:.3f} % of speed, {direction:.3f} deg of direction"


def main(argv: list[str]) -> None:
    """The command line of the module docstring."""
    if len(argv) < 2 or not all(":" in a for a in argv[1:]):
        raise SystemExit("usage: python -m hopplan.engines.reflight OUT.md PROBLEM.toml:PLAN_DIR...")
    out, pairs = Path(argv[0]), [a.split(":", 1) for a in argv[1:]]
    rows = [reflight(Path(p), Path(d)) for p, d in pairs]
    tol = load_problem(Path(pairs[0][0])).defaults.plan
    with atomic_path(out) as tmp:
        tmp.write_text(table(rows, tol.family_speed_tolerance_frac, tol.family_direction_tolerance_deg))


if __name__ == "__main__":
    main(sys.argv[1:])
