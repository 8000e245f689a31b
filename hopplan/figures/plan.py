"""The servo-family figure of a plan: one command flown by every servo of the family.

Left: the commanded q4 rate and each member's simulated rate over the toss, with the
settle cruise and the release marked (the members meet the command in the cruise, before
the release). Right: each member's AB1 launch velocity against the target, with the
family's tolerance drawn around the target.

    python -m hopplan.figures.plan PROBLEM DIRECTION_DEG SPEED_M_S START_DEG|free OUT.png
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

from hopplan.figures.hop import new_figure, save
from hopplan.plan.result import Plan
from hopplan.plan.robust import family
from hopplan.simulate import simulate

AFTER_RELEASE_S = 0.3  # the rate plot runs this far past the release


def family_figure(p: Plan, path: Path) -> None:
    """Draw `p`'s command flown by every member of the servo family into `path` (PNG)."""
    from matplotlib.ticker import MaxNLocator

    model, cmd, target = p.model, p.command, p.target
    d = p.problem.defaults.plan
    fig = new_figure(11.0, 4.6, f"{p.problem.name}: one plan ({target.speed_m_s:.3g} m/s toward "
                     f"{math.degrees(target.direction_rad):.1f} deg) flown by every servo of the family; "
                     f"worst miss {100 * p.robustness.worst_speed_frac:.2f} % of speed, "
                     f"{p.robustness.worst_direction_deg:.2f} deg", left_in=0.8, right_in=0.3)
    rate_ax, v_ax = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.6, 1.0], "wspace": 0.3})
    end = cmd.release_time_s + AFTER_RELEASE_S
    t = np.linspace(0.0, end, 600)
    rate_ax.plot(t, [math.degrees(cmd.at(ti)[1]) for ti in t], color="black", lw=2.5, label="command (the plan)")
    for name, servo in family(model).items():
        hop = simulate(model, cmd, servo=servo, release_time_s=cmd.gripper_open_s, duration_s=end)
        c = hop.columns
        line, = rate_ax.plot(c["t"], np.degrees(c["q4dot"]), lw=1.2, label=name)
        m = p.robustness.members[name]
        v = m.release.ab1.velocity_m_s
        v_ax.plot(v[0], v[1], "o", color=line.get_color(), ms=7,
                  label=f"{name}: {100 * m.speed_error_frac:+.2f} %, {m.direction_error_deg:+.2f} deg")
    settle = p.robustness.settle_s
    rate_ax.axvspan(cmd.release_time_s - settle, cmd.release_time_s, color="0.9",
                    label=f"settle cruise ({settle:.2f} s)")
    rate_ax.axvline(cmd.release_time_s, color="tab:red", ls="--", label="release")
    rate_ax.set(xlabel="time from toss start [s]", ylabel="q4 rate [deg/s]", title="q4 rate: command and servos")
    rate_ax.legend(fontsize=8, loc="best")
    tv = target.velocity
    ring = np.linspace(0, math.tau, 200)
    radius = d.family_speed_tolerance_frac * target.speed_m_s
    v_ax.plot(tv[0] + radius * np.cos(ring), tv[1] + radius * np.sin(ring), color="0.5", lw=1,
              label=f"{100 * d.family_speed_tolerance_frac:g} % of the target speed")
    v_ax.plot(tv[0], tv[1], "+", color="black", ms=14, mew=2, label="target")
    v_ax.set(xlabel="AB1 launch vx [m/s]", ylabel="AB1 launch vy [m/s]", title="AB1 launch velocity",
             xlim=(tv[0] - 2 * radius, tv[0] + 2 * radius), ylim=(tv[1] - 2 * radius, tv[1] + 2 * radius))
    v_ax.set_aspect("equal", adjustable="box")
    v_ax.xaxis.set_major_locator(MaxNLocator(4))
    v_ax.legend(fontsize=7, loc="upper left")
    save(fig, path)


def main(argv: list[str]) -> None:
    """The command line of the module docstring: plan the target and draw its family figure."""
    from hopplan.model import HopModel
    from hopplan.plan import Target, plan
    from hopplan.problem import load_problem

    problem_path, direction, speed, start, out = argv
    model = HopModel(load_problem(Path(problem_path)))
    start_rad = None if start == "free" else math.radians(float(start))
    family_figure(plan(model, Target.from_degrees(float(direction), float(speed)), start_rad=start_rad), Path(out))


if __name__ == "__main__":
    main(sys.argv[1:])
