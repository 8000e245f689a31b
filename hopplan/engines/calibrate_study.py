"""Rehearse, diagnose, calibrate, replan, hit: the loop of issue 11 shown on the independent MuJoCo engine.

`python -m hopplan.engines.calibrate_study results/calibrate [--workers N] [--only NAME,...]`

Each scenario is a testbed whose physics the problem file does not have, concealed in MuJoCo
(engines/mujoco.py: a release delay, a body mass, other servo gains, a tilt, and combinations).
For each one:

1. a rehearsal is flown there with the problem's nominal command and measured as a testbed would
   record it (engines/mujoco.synthesize), and written as a recording;
2. `hopplan diagnose REC --problem P --calibrated FILE.toml` writes the calibrated problem (the
   command itself, as a user runs it), where that option exists;
3. the plans (TARGETS: launch velocities; PLACES: `--to` points about 1.5 m away) are made for the
   nominal problem, the calibrated one and, as the ceiling a perfect calibration reaches, the
   problem with the concealed truth written in (`truth_problem`);
4. each plan's commands.csv is written, read back (commands.read_commands_csv) and flown in the
   same MuJoCo world, the gripper commanded open at the file's first gripper_open = 1 row, from rest
   at the toss start (the plans start there); the launch's misses, and for places the closest
   approach of AB1's CoM (MuJoCo's subtree CoM over the flight), are recorded.

Writes misses.csv, places.csv, calibrated.csv and summary.md.
"""

from __future__ import annotations

import argparse
import csv
import math
import re
import subprocess
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hopplan.commands import read_commands_csv, write_commands_csv
from hopplan.engines.mujoco import Measurement, World, fly, parse_effect, synthesize, world_of
from hopplan.errors import HopplanError
from hopplan.model import HopModel
from hopplan.problem import Problem, load_problem

PROBLEM = Path(__file__).resolve().parents[2] / "problems" / "nps_fss_s3.toml"
# (name, the concealed effects as engine --effect specs)
SCENARIOS = (
    ("release_delay", ("release_delay=dt:0.06",)),
    ("mass_error", ("mass_error=vehicle:AB2,mass_kg:11.5",)),
    ("stiff_servo", ("servo_gains=kp:300,kd:14",)),
    ("tilt", ("table_tilt=ax:0.0002,ay:-0.0001",)),
    ("issue_11", ("release_delay=dt:0.06", "mass_error=vehicle:AB2,mass_kg:11.5", "servo_gains=kp:300,kd:14")),
    ("all_four", ("release_delay=dt:0.04", "mass_error=vehicle:AB2,mass_kg:11.0", "servo_gains=kp:90,kd:5",
                  "table_tilt=ax:-0.00015,ay:0.0002")),
)
# (direction [deg], speed [m/s], start angle [deg] or None: free)
TARGETS = ((-127.5, 0.045, 90.0), (-140.0, 0.025, 90.0), (-30.0, 0.05, None), (12.0, 0.05, None))
# (x [m], y [m], start angle [deg] or None): about 1.5 m from AB1 at rest
PLACES = ((-0.9, -1.2, None), (1.4, -0.5, None), (-0.9, -1.2, 90.0))
VARIANTS = ("nominal", "calibrated", "truth")
REHEARSAL_S = 10.0  # the rehearsal's run after its 1 s rest
AFTER_PASS_S = 2.0  # a place's flight goes on this long past the planned pass
SEED = 1100
SPEED_TOL, DIRECTION_TOL_DEG = 0.02, 1.5  # issue 11's targets: a calibrated plan within 2 % and 1.5 deg,
PLACE_TOL_M = 0.02  # a --to plan within 2 cm


@dataclass(frozen=True)
class Truth:
    """What a scenario conceals, in the problem file's terms."""

    latency_s: float = 0.0
    masses_kg: tuple[tuple[str, float], ...] = ()
    gains: tuple[float, float] | None = None
    tilt_m_s2: tuple[float, float] = (0.0, 0.0)


def truth_of(world: World) -> Truth:
    """The concealed physics of a MuJoCo world."""
    return Truth(world.release_delay_s, world.masses_kg, world.gains, world.tilt_m_s2)


def truth_problem(problem: Problem, truth: Truth) -> Problem:
    """The problem with the concealed truth written in: [gripper] latency_s, the body's mass (its
    inertia as the engine keeps it: unchanged), the position loop's gains, the [physics] tilt where
    the problem has that table."""
    update: dict = {"gripper": problem.gripper.model_copy(update={"latency_s": truth.latency_s})}
    links = {name: getattr(problem.links, name) for name in ("L1", "L2", "L3", "L4")}
    for link, kg in truth.masses_kg:
        links[link] = links[link].model_copy(update={"mass_kg": kg})
    update["links"] = problem.links.model_copy(update=links)
    if truth.gains is not None:
        loop = problem.servo.position_loop.model_copy(update={"kp_n_m_rad": truth.gains[0],
                                                              "kd_n_m_s_rad": truth.gains[1]})
        update["servo"] = problem.servo.model_copy(update={"position_loop": loop})
    update["physics"] = problem.physics.model_copy(update={"tilt_m_s2": truth.tilt_m_s2})
    return problem.model_copy(update=update)


def values(problem: Problem) -> dict[str, float]:
    """The values a calibration may change, by name (SI): latency, body masses, position-loop gains, tilt."""
    out = {"latency_s": problem.gripper.latency_s, "L1 mass_kg": problem.links.L1.mass_kg,
           "L4 mass_kg": problem.links.L4.mass_kg, "L4 inertia_kg_m2": problem.links.L4.inertia_kg_m2,
           "kp_n_m_rad": problem.servo.position_loop.kp_n_m_rad,
           "kd_n_m_s_rad": problem.servo.position_loop.kd_n_m_s_rad}
    out["tilt_x_m_s2"], out["tilt_y_m_s2"] = problem.physics.tilt_m_s2
    return out


def calibrated_problem(recording: Path, out: Path) -> Problem | None:
    """`hopplan diagnose REC --problem P --calibrated OUT` as a user runs it; None where the option
    does not exist (or the command fails: the reason goes to stderr)."""
    r = subprocess.run([sys.executable, "-m", "hopplan", "diagnose", str(recording), "--problem", str(PROBLEM),
                        "--calibrated", str(out), "--out", str(out.parent / "diagnosis")],
                       capture_output=True, text=True)
    if r.returncode != 0 or not out.exists():
        print(f"calibrate: {recording.name}: {(r.stderr.strip().splitlines() or ['no output'])[-1]}", file=sys.stderr)
        return None
    return load_problem(out)


def fly_file(model: HopModel, cmd, world: World, folder: Path, duration_s: float):
    """Write the command's commands.csv, read it back and fly it in MuJoCo's `world` from rest at the
    toss start, the gripper commanded open at the file's open row. `model` is the testbed's nominal
    one (the engine builds its chain, its servo gains and its gripper latency from it; `world` holds
    what is concealed), never a plan's calibrated one."""
    path = folder / "commands.csv"
    write_commands_csv(cmd, path, model.problem.command.rate_hz)
    flown = read_commands_csv(path)
    return fly(model, flown, world, rest_s=0.0, duration_s=duration_s, open_time_s=flown.gripper_open_s)


def closest_in(flight, point: np.ndarray) -> tuple[float, float]:
    """The closest approach [m] of AB1's CoM to `point` after separation in a MuJoCo flight, and when [s]."""
    t = flight.t[flight.t >= flight.separation_time_s][::10]
    d = np.hypot(*(flight.com("L1", t) - point).T)
    k = int(np.argmin(d))
    return float(d[k]), float(t[k])


def run_scenario(name: str, specs: tuple[str, ...], seed: int) -> dict:
    """One scenario: rehearse, calibrate, plan every target and place for each variant, fly them."""
    from hopplan.plan import Target, plan
    from hopplan.plan.place import Place, plan_to
    from hopplan.plan.target import misses

    nominal = load_problem(PROBLEM)
    base = HopModel(nominal)
    effects = [parse_effect(s, base) for s in specs]
    world = world_of(effects)
    truth = truth_of(world)
    with tempfile.TemporaryDirectory(prefix=f"calibrate-{name}-") as tmp:
        folder = Path(tmp)
        cols, meta = synthesize(base, effects, seed, duration_s=REHEARSAL_S, measurement=Measurement())
        from hopplan.io.recording import write_recording

        rec = folder / f"rehearsal_{name}.csv"
        write_recording(rec, cols, meta)
        problems = {"nominal": nominal, "calibrated": calibrated_problem(rec, folder / "calibrated.toml"),
                    "truth": truth_problem(nominal, truth)}
        calibrated_text = (folder / "calibrated.toml").read_text() if problems["calibrated"] else None
        known = {v: values(pr) for v, pr in problems.items() if pr is not None}
        table = {k: {v: known[v][k] if v in known else None for v in problems} for k in known["truth"]}
        rows, places = [], []
        for variant, problem in problems.items():
            if problem is None:
                continue
            model = HopModel(problem)
            for direction, speed, start in TARGETS:
                row = {"scenario": name, "variant": variant, "target": f"{direction:g} deg, {speed:g} m/s, SA "
                       f"{'free' if start is None else f'{start:g}'}"}
                try:
                    target = Target.from_degrees(direction, speed)
                    p = plan(model, target, start_rad=_rad(start))
                    f = fly_file(base, p.command, world, folder, p.command.release_time_s + 0.5)
                    row["speed_err"], row["dir_err_deg"] = misses(target, np.array(f.ab1.velocity_m_s))
                except HopplanError as exc:
                    row["exit"], row["error"] = exc.exit_code, refusal(exc)
                rows.append(row)
            for x, y, start in PLACES:
                row = {"scenario": name, "variant": variant, "place": f"({x:g}, {y:g}) m, SA "
                       f"{'free' if start is None else f'{start:g}'}"}
                try:
                    pp = plan_to(model, Place(x, y), start_rad=_rad(start))
                    f = fly_file(base, pp.plan.command, world, folder, pp.passed.time_s + AFTER_PASS_S)
                    row["miss_m"], row["time_s"] = closest_in(f, np.array([x, y]))
                    row["planned_time_s"], row["hop_m"] = pp.passed.time_s, math.dist(pp.release.ab1_com_m, (x, y))
                except HopplanError as exc:
                    row["exit"], row["error"] = exc.exit_code, refusal(exc)
                places.append(row)
    return {"scenario": name, "specs": specs, "rows": rows, "places": places,
            "calibrated_toml": calibrated_text, "values": table}


def refusal(exc: HopplanError) -> str:
    """A plan's refusal in a few words, without the problem file's path: the closest reachable launch
    (a velocity target) or the closest approach (a place), else the message's first reason."""
    text = str(exc)
    if m := re.search(r"closest reachable launch is ([0-9.e+-]+) m/s toward ([0-9.e+-]+) deg", text):
        return f"closest reachable {float(m[1]):.4g} m/s toward {float(m[2]):.2f} deg"
    if m := re.search(r"closest approach is ([0-9.e+-]+) m", text):
        return f"{text.split('): ', 1)[-1].split(';')[0]}: closest approach {100 * float(m[1]):.1f} cm"
    return text.split("): ", 1)[-1].split(";")[0]


def _rad(deg: float | None) -> float | None:
    return None if deg is None else math.radians(deg)


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:+.2f} %"


def _hit(row: dict) -> bool:
    """A velocity plan within the issue's 2 % and 1.5 deg when flown."""
    return "error" not in row and abs(row["speed_err"]) <= SPEED_TOL and abs(row["dir_err_deg"]) <= DIRECTION_TOL_DEG


def _passed(row: dict) -> bool:
    """A --to plan whose flight passes within the issue's 2 cm."""
    return "error" not in row and row["miss_m"] <= PLACE_TOL_M


def tally(results: list[dict], kind: str, ok) -> dict:
    """Per variant, how many of the targets (kind: "rows") or places ("places") that the true testbed
    can reach (its plan is not refused as out of reach, exit 3) the variant's plans hit (`ok`), and
    the targets out of reach for the truth too (not misses of a calibration: no plan can hit them)."""
    key = "target" if kind == "rows" else "place"
    out_of_reach = {(r["scenario"], row[key]) for r in results for row in r[kind]
                    if row["variant"] == "truth" and row.get("exit") == 3}
    hits = {v: sum(1 for r in results for row in r[kind] if row["variant"] == v and ok(row)
                   and (r["scenario"], row[key]) not in out_of_reach) for v in VARIANTS}
    n = sum(1 for r in results for row in r[kind] if row["variant"] == "truth") - len(out_of_reach)
    refused = sum(1 for r in results for row in r[kind] if row["variant"] == "calibrated" and row.get("exit") == 3
                  and (r["scenario"], row[key]) in out_of_reach)
    return {"hits": hits, "n": n, "out_of_reach": len(out_of_reach), "calibrated_refused": refused}


def _cell(row: dict | None, shown) -> str:
    if row is None:
        return "-"
    return f"exit {row['exit']}: {row['error']}" if "error" in row else shown(row)


def summary(results: list[dict], line: str) -> list[str]:
    """summary.md's lines."""
    launches, places = tally(results, "rows", _hit), tally(results, "places", _passed)
    hops = [row["hop_m"] for r in results for row in r["places"] if "hop_m" in row]

    def headline(t: dict, what: str, within: str) -> str:
        return (f"- {what} within {within}, of the {t['n']} that the true testbed can reach: calibrated "
                f"{t['hits']['calibrated']}, nominal {t['hits']['nominal']}, truth {t['hits']['truth']}. "
                f"{t['out_of_reach']} more are out of its reach (the truth's plan exits 3; the calibrated plan was "
                f"refused there too for {t['calibrated_refused']}): no plan can hit them, so they are not counted")

    lines = ["# Calibrate from a rehearsal, replan, hit: shown on the MuJoCo engine (issue 11)", "",
             f"Problem: nps_fss_s3. Every number below is a plan's commands.csv flown in the independent MuJoCo "
             f"engine (engines/mujoco.py) with the scenario's physics concealed; the plans were made and verified "
             f"in hopplan's own simulator. Rehearsals: the nominal command, {REHEARSAL_S:g} s after a 1 s rest, "
             f"measured at 100 Hz with 0.5 mm and 0.003 rad mocap noise and the 0.088 deg encoder. 'truth' is "
             f"the problem with the concealed physics written in: the ceiling a perfect calibration reaches.", "",
             headline(launches, "launch velocity plans", f"{100 * SPEED_TOL:g} % and {DIRECTION_TOL_DEG:g} deg"),
             headline(places, "`--to` plans", f"{100 * PLACE_TOL_M:g} cm")
             + (f" (hops of {min(hops):.2f}-{max(hops):.2f} m)" if hops else ""), "",
             "An exit cell is the plan's refusal: its exit code (3: out of reach) and the closest reachable "
             "launch or the closest approach.", "",
             "## Launch velocity plans: misses in MuJoCo (speed %, direction deg)", "",
             "| scenario | target | " + " | ".join(VARIANTS) + " |", "|---|---|" + "---|" * len(VARIANTS)]
    for r in results:
        for t in dict.fromkeys(row["target"] for row in r["rows"]):
            cells = [_cell(next((x for x in r["rows"] if x["target"] == t and x["variant"] == v), None),
                           lambda row: f"{_pct(row['speed_err'])}, {row['dir_err_deg']:+.2f} deg") for v in VARIANTS]
            lines.append(f"| {r['scenario']} | {t} | " + " | ".join(cells) + " |")
    lines += ["", "## `--to` plans: closest approach of AB1's CoM in MuJoCo [cm]", "",
              "| scenario | place | hop [m] | " + " | ".join(VARIANTS) + " |", "|---|---|---|" + "---|" * len(VARIANTS)]
    for r in results:
        for p in dict.fromkeys(row["place"] for row in r["places"]):
            rows = [next((x for x in r["places"] if x["place"] == p and x["variant"] == v), None) for v in VARIANTS]
            hop = next((f"{row['hop_m']:.2f}" for row in rows if row is not None and "hop_m" in row), "-")
            cells = [_cell(row, lambda row: f"{100 * row['miss_m']:.2f} (t {row['time_s']:.1f} s)") for row in rows]
            lines.append(f"| {r['scenario']} | {p} | {hop} | " + " | ".join(cells) + " |")
    lines += ["", "## Concealed physics and the calibrated problem", "",
              "| scenario | concealed (engine --effect) |", "|---|---|"]
    lines += [f"| {r['scenario']} | {'; '.join(r['specs'])} |" for r in results]
    lines += ["", "Values (SI) of the problem files: the nominal file, the truth written in, and what "
              "`diagnose --calibrated` wrote (its 95 % intervals are in calibrated_SCENARIO.toml).", "",
              "| scenario | value | nominal | truth | calibrated |", "|---|---|---|---|---|"]
    for r in results:
        for key, by in r["values"].items():
            if by["truth"] != by["nominal"] or (by["calibrated"] is not None and by["calibrated"] != by["nominal"]):
                cells = ["-" if by[v] is None else f"{by[v]:.5g}" for v in ("nominal", "truth", "calibrated")]
                lines.append(f"| {r['scenario']} | {key} | " + " | ".join(cells) + " |")
    lines += ["", f"Regenerate: {line}"]
    return lines


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="", help="comma-separated scenario names (default: all)")
    a = ap.parse_args(argv)
    chosen = [s for s in SCENARIOS if not a.only or s[0] in a.only.split(",")]
    with ProcessPoolExecutor(a.workers) as pool:
        results = list(pool.map(run_scenario, *zip(*[(n, s, SEED + 10 * k) for k, (n, s) in enumerate(chosen)],
                                                   strict=True)))
    a.out.mkdir(parents=True, exist_ok=True)
    with (a.out / "misses.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "variant", "target", "speed_error_frac", "direction_error_deg", "exit", "error"])
        for r in results:
            for row in r["rows"]:
                w.writerow([row["scenario"], row["variant"], row["target"], f"{row.get('speed_err', math.nan):.5f}",
                            f"{row.get('dir_err_deg', math.nan):.4f}", row.get("exit", 0), row.get("error", "")])
    with (a.out / "places.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["scenario", "variant", "place", "hop_m", "miss_m", "time_s", "planned_time_s", "exit",
                    "error"])
        for r in results:
            for row in r["places"]:
                w.writerow([row["scenario"], row["variant"], row["place"], f"{row.get('hop_m', math.nan):.3f}",
                            f"{row.get('miss_m', math.nan):.5f}", f"{row.get('time_s', math.nan):.2f}",
                            f"{row.get('planned_time_s', math.nan):.2f}", row.get("exit", 0),
                            row.get("error", "")])
    for r in results:
        if r["calibrated_toml"]:
            (a.out / f"calibrated_{r['scenario']}.toml").write_text(r["calibrated_toml"])
    line = f"python -m hopplan.engines.calibrate_study {a.out}" + (f" --only {a.only}" if a.only else "")
    lines = summary(results, line)
    (a.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
