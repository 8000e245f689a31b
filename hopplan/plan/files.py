"""The files an accepted plan is written as: commands.csv, the verified hop, figures, plan.json.

Only a `Plan` (which exists only once its verification passed) can be written, and
each file is written whole (output.atomic_path); plan.json comes last, so a folder
with a plan.json holds a complete plan.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from hopplan.commands import write_commands_csv
from hopplan.io.hopfiles import HOP_FILES, write_hop
from hopplan.io.output import write_json
from hopplan.limits import torque_use
from hopplan.plan.place import PlacePlan
from hopplan.plan.result import Plan
from hopplan.results import Hop
from hopplan.scenario import NOMINAL
from hopplan.simulate import simulate

PLAN_FILES = ("commands.csv", *HOP_FILES, "plan.json")  # and HOP_ANIMATION with animate=True
AFTER_PASS_S = 2.0  # a plan to a place is written this long past its pass [s]


def limits_report(p: Plan, hop: Hop, commands: dict[str, np.ndarray]) -> dict:
    """Every limit the plan is held to, its value and how close planned, commanded and flown came."""
    prob, planned = p.problem, p.planned()
    c, s, q4 = prob.command, prob.servo, prob.joints.q4
    dt = 1.0 / c.rate_hz
    jerk = np.diff(commands["q4ddot_cmd"]) / dt
    cols = hop.columns
    deg = math.degrees

    def peak(x: np.ndarray) -> float:
        """Largest magnitude of a series."""
        return float(np.max(np.abs(x)))

    return {
        "q4_angle_deg": {
            "lower": q4.lower_deg, "upper": q4.upper_deg,
            "commanded_min": deg(commands["q4_cmd"].min()), "commanded_max": deg(commands["q4_cmd"].max()),
            "simulated_min": deg(np.nanmin(cols["q4"])), "simulated_max": deg(np.nanmax(cols["q4"])),
        },
        "command_velocity_deg_s": {
            "limit": deg(c.max_velocity_rad_s), "planned_peak": deg(peak(planned["q4dot"])),
            "commanded_peak": deg(peak(commands["q4dot_cmd"])),
            "used_frac": peak(commands["q4dot_cmd"]) / c.max_velocity_rad_s,
        },
        "command_acceleration_deg_s2": {
            "limit": deg(c.max_acceleration_rad_s2), "planned_peak": deg(peak(planned["q4ddot"])),
            "commanded_peak": deg(peak(commands["q4ddot_cmd"])),
            "used_frac": peak(commands["q4ddot_cmd"]) / c.max_acceleration_rad_s2,
        },
        "command_jerk_deg_s3": {
            "limit": deg(c.max_jerk_rad_s3), "commanded_peak_differenced": deg(peak(jerk)),
            "used_frac": peak(jerk) / c.max_jerk_rad_s3,
        },
        "servo_speed_deg_s": {
            "no_load": deg(s.no_load_speed_rad_s), "planned_peak": deg(peak(planned["q4dot"])),
            "simulated_peak": deg(peak(cols["q4dot"])), "used_frac": peak(cols["q4dot"]) / s.no_load_speed_rad_s,
        },
        "servo_torque_speed": {
            "stall_torque_n_m": s.stall_torque_n_m,
            "planned_peak_n_m": peak(planned["tau4"]), "simulated_peak_n_m": peak(cols["tau4"]),
            "planned_used_frac": torque_use(s, planned["q4dot"], planned["tau4"]),
            "simulated_used_frac": torque_use(s, cols["q4dot"], cols["tau4"]),
        },
    }


def write_plan(p: Plan | PlacePlan, out: Path, *, animate: bool = False) -> list[Path]:
    """Write an accepted plan (or plan to a place) into folder `out`; return the paths written.

    commands.csv (the servo's setpoints at the [command] rate); the verified hop as
    write_hop writes it, flown [defaults.plan] duration_s past the release, or for a place
    with its physics until AFTER_PASS_S past the pass (trajectory.csv, summary.json,
    ghost.png, momentum.png, and hop.gif with `animate`); joint.png redrawn with the
    planned, commanded and simulated q4; and plan.json, last.
    """
    place = p if isinstance(p, PlacePlan) else None
    p = place.plan if place is not None else p
    prob, cmd = p.problem, p.command
    duration = cmd.release_time_s + prob.defaults.plan.duration_s
    if place is not None:
        duration = max(duration, place.passed.time_s + AFTER_PASS_S)
    hop = simulate(p.model, cmd, servo=p.servo, release_time_s=cmd.gripper_open_s, duration_s=duration,
                   physics=NOMINAL if place is None else place.physics)
    paths = [out / PLAN_FILES[0]]
    write_commands_csv(cmd, paths[0], prob.command.rate_hz)
    target = p.target
    aim = f"{target.speed_m_s:.3g} m/s toward {math.degrees(target.direction_rad):.1f} deg"
    if place is not None:
        aim = f"AB1 past {place.place.label()} ({aim})"
    title = f"{prob.name}: plan for {aim}, {p.servo.name} servo"
    planned = {"planned (the command, to release)": p.planned()}
    paths += write_hop(p.model, hop, cmd, out, animate=animate, name="plan", title=title, joint_series=planned,
                       place_xy=None if place is None else (place.place.x_m, place.place.y_m))
    commands = cmd.sample(prob.command.rate_hz)

    doc = (place or p).to_json()
    doc["limits"] = limits_report(p, hop, commands)
    doc["files"] = [path.name for path in paths] + ["plan.json"]
    write_json(out / "plan.json", doc)
    return [*paths, out / "plan.json"]
