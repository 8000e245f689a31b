"""The diagnosis's blind study on recordings from the MuJoCo engine (issue 10): held-out data.

`python -m hopplan.engines.study results/mujoco [--per-effect N] [--per-pair M] [--duration S] [--seed K]
[--scale F]`
flies each class (single effects and PAIRS of them) in MuJoCo (engines/mujoco.py) with the
diagnosis study's own random draws (diagnose study `draw`: each effect clearly present; `--scale`
shrinks them toward no effect), measures it with random testbed
artefacts (50-120 Hz, stamps jittering up to 1 ms, up to 3 % dropped cells, mocap noise
0.5-2 mm and 0.003-0.01 rad, the quantised encoder), diagnoses it as `hopplan diagnose`
does, and writes confusion.csv, params.csv and summary.md. Two classes must name nothing:
nominal runs, and runs whose servo has other PD gains (q4 is recorded, so the joint's
replay absorbs them). servo_slowdown is not studied: the engine's servo is a PD loop.
Three classes are physics outside the diagnosis's library (`OUTSIDE`: a bowl-shaped table,
stiction, a tracked frame offset from the body's CoM), drawn at full size whatever `--scale`:
their right answer is "unexplained" (an unexplained mismatch, nothing named), in the right
place (`located`).
"""

from __future__ import annotations

import argparse
import cmath
import csv
import math
import tempfile
from pathlib import Path

import numpy as np

from hopplan.diagnose.study import PROBLEM, confusion_table, draw, exactly_right, first_right, outcome
from hopplan.engines.mujoco import OUTSIDE_LIBRARY, Measurement, synthesize
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.progress import run_timed

OUTSIDE = OUTSIDE_LIBRARY  # physics the library does not have: an unexplained mismatch is the right answer
SINGLES = ("nominal", "servo_gains", "table_tilt", "drag", "release_impulse", "release_delay", "mass_error",
           "coupling_compliance", "time_offset")
# Pairs that a testbed may well show together: a tilted table with drag, with a mass error, with a
# soft q6; a kick at the release with a mass error; a late release with drag.
PAIRS = ("table_tilt+drag", "table_tilt+mass_error", "release_impulse+mass_error", "drag+release_delay",
         "table_tilt+coupling_compliance")
CLASSES = (*SINGLES, *OUTSIDE, *PAIRS)
NOTHING = ("nominal", "servo_gains")


def expected(name: str) -> str:
    return "nothing" if name in NOTHING else "unexplained" if name in OUTSIDE else name


def draw_outside(name: str, rng: np.random.Generator) -> list:
    """Physics outside the library, clearly present: a bowl of 0.6-1.5 km radius centred on the
    stack's CoM at rest (a pure gradient: no tilt there); pads that grip below 42-50 mm/s (the
    vehicles launch at about 37 mm/s) with 8-20 mm/s^2, which stops them in the coast; a vehicle's
    tracked frame 8-20 mm from its CoM in any direction."""
    if name == "bowl":
        return [("bowl", {"radius_m": float(rng.uniform(600.0, 1500.0)), "cx_m": 0.0, "cy_m": 0.0})]
    if name == "stiction":
        return [("stiction", {"speed_m_s": float(rng.uniform(0.042, 0.05)),
                              "accel_m_s2": float(rng.uniform(0.008, 0.02))})]
    r, turn = float(rng.uniform(0.008, 0.02)), float(rng.uniform(0.0, 2.0 * math.pi))
    return [("frame_offset", {"vehicle": str(rng.choice(["AB1", "AB2"])), "dx_m": r * math.cos(turn),
                              "dy_m": r * math.sin(turn)})]


def located(name: str, effects: list, where: dict | None) -> bool:
    """An out-of-library mismatch is placed right: a bowl's and stiction's in the coast on both
    vehicles, a frame offset's on the vehicle whose frame is off (with a fifth of the misfit or more:
    the other vehicle often shares it, as the stack's pose at rest ties the two tracked frames)."""
    if where is None:
        return False
    if name == "frame_offset":
        return effects[0][1]["vehicle"] in where["bodies"]
    return "coast" in where["phases"] and set(where["bodies"]) == {"AB1", "AB2"}


def draw_measurement(rng: np.random.Generator) -> Measurement:
    """A testbed's artefacts, drawn across the ranges issue 10 names."""
    return Measurement(rate_hz=float(rng.uniform(50.0, 120.0)), jitter_s=float(rng.uniform(0.0, 1e-3)),
                       drop_fraction=float(rng.uniform(0.0, 0.03)), position_noise_m=float(rng.uniform(0.5e-3, 2e-3)),
                       angle_noise_rad=float(rng.uniform(0.003, 0.01)))


def draw_effects(name: str, rng: np.random.Generator, model: HopModel, scale: float = 1.0) -> list:
    """The class's effects: the diagnosis study's draw, or other servo gains (the engine's own).

    `scale` shrinks each drawn effect toward its "no effect" value (not a spring's: a stiffer
    spring is the subtler one, and it has no finite such value)."""
    if name in OUTSIDE:
        return draw_outside(name, rng)
    if name == "servo_gains":
        return [("servo_gains", {"kp": float(rng.uniform(100.0, 220.0)), "kd": float(rng.uniform(5.0, 12.0))})]
    out = []
    for effect, values in draw(name, rng, model):
        if all(p.null is not None for p in effect.params):
            values = {p.name: p.null + scale * (values[p.name] - p.null) for p in effect.params}
        out.append((effect, values))
    return out


def run_one(name: str, seed: int, duration_s: float, scale: float = 1.0) -> dict:
    """Fly one recording of class `name` in MuJoCo (effects at `scale`), diagnose it blind, score it."""
    from hopplan.diagnose import diagnose
    from hopplan.io.recording import read_recording, write_recording

    model = HopModel(load_problem(PROBLEM))
    rng = np.random.default_rng(seed)
    effects = draw_effects(name, rng, model, scale)
    measurement = draw_measurement(rng)
    cols, meta = synthesize(model, effects, seed, duration_s=duration_s, measurement=measurement)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"mujoco_{name}_{seed}.csv"
        write_recording(path, cols, meta)
        d = diagnose(read_recording(path), model, workers=1)  # the study runs recordings side by side
    row = outcome(d, name, seed, effects, nothing=(*NOTHING, *OUTSIDE))  # neither may name an effect
    if name in OUTSIDE:
        row["located"] = row["named"] == "unexplained" and located(name, effects, row["where"])
    return {**row, "rate_hz": measurement.rate_hz,
            "position_mm": measurement.position_noise_m * 1e3, "reduced_chi2": d.nominal.chi2 / d.nominal.n}


def summary(rows: list[dict], argv_line: str, duration_s: float, seed: int, scale: float) -> list[str]:
    """summary.md's lines: the counts, the confusion table, the parameter errors."""
    right = sum(first_right(r["named"], expected(r["true"])) for r in rows)
    exact = sum(exactly_right(r["named"], expected(r["true"])) for r in rows)
    nothing = [r for r in rows if r["true"] in NOTHING]
    outside = [r for r in rows if r["true"] in OUTSIDE]
    params = [p for r in rows for p in r["params"]]
    err: dict[str, list[float]] = {}
    for p in params:
        key = p["param"].split("(")[0] + "." + p["param"].split(".")[-1] if "(" in p["param"] else p["param"]
        err.setdefault(key, []).append(p["estimate"] / p["true"] - 1.0)  # > 0: too large in magnitude
    lines = [f"# Diagnosis study on the MuJoCo engine: {len(rows)} recordings ({duration_s:g} s after a 1 s rest, "
             f"nps_fss_s3, seeds from {seed}, effects at {scale:g} x the diagnosis study's draws)", "",
             f"- exactly right (the true effect, nothing more): {exact}/{len(rows)}; first named right: "
             f"{right}/{len(rows)}",
             f"- nothing named where nothing was concealed: "
             f"{sum(r['named'] == 'nothing' for r in nothing)}/{len(nothing)}",
             f"- physics outside the library ({', '.join(OUTSIDE)}) called an unexplained mismatch, nothing named: "
             f"{sum(r['named'] == 'unexplained' for r in outside)}/{len(outside)}; in the right place (`located`: "
             f"the coast and both vehicles, or the offset vehicle): {sum(r['located'] for r in outside)}/"
             f"{len(outside)}",
             f"- true parameter inside its 95 % interval: {sum(p['inside'] for p in params)}/{len(params)}; "
             f"within 15 %: {sum(abs(e) <= 0.15 for v in err.values() for e in v)}/{len(params)}",
             "- each recording measured with drawn artefacts: 50-120 Hz, stamps jittering up to 1 ms, up to 3 % "
             "dropped cells, 0.5-2 mm and 0.003-0.01 rad mocap noise, the encoder at 0.088 deg", "",
             "Confusion (rows: concealed; columns: named):", "", *confusion_table(rows, CLASSES), "",
             "| parameter | relative errors (estimate / true - 1) |", "|---|---|"]
    lines += [f"| {k} | {', '.join(f'{e:+.1%}' for e in v)} |" for k, v in sorted(err.items())]
    lines += ["", "| vector | magnitude (estimate / true - 1) | direction error [deg] |", "|---|---|---|"]
    for name, (a, b) in (("table_tilt", ("ax", "ay")), ("release_impulse", ("jx", "jy"))):
        for r in rows:
            v = {p["param"].split(".")[1]: p for p in r["params"] if p["param"].startswith(name)}
            if len(v) == 2:
                true, est = (complex(v[a][k], v[b][k]) for k in ("true", "estimate"))
                turn = math.degrees(cmath.phase(est / true))
                lines.append(f"| {name} (seed {r['seed']}) | {abs(est) / abs(true) - 1:+.1%} | {turn:+.2f} |")
    lines += ["", "| class | seed | named | alternatives | nominal chi2/N | unexplained: where |",
              "|---|---|---|---|---|---|"]
    lines += [f"| {r['true']} | {r['seed']} | {r['named']} | {', '.join(r['alternatives']) or '-'} | "
              f"{r['reduced_chi2']:.3g} | {_where(r['where'])} |" for r in rows]
    lines += ["", f"Regenerate: {argv_line}"]
    return lines


def _where(where: dict | None) -> str:
    """'coast 3.1-11.0 s, AB1 and AB2' for an unexplained mismatch, '-' otherwise."""
    if where is None:
        return "-"
    return f"{'+'.join(where['phases'])} {where['t_start']:.1f}-{where['t_end']:.1f} s, {' and '.join(where['bodies'])}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--per-effect", type=int, default=2)
    ap.add_argument("--per-pair", type=int, default=None, help="recordings of each pair class (default: --per-effect)")
    ap.add_argument("--duration", type=float, default=10.0, help="run length after the rest segment [s]")
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--scale", type=float, default=1.0,
                    help="each effect this fraction of its draw (toward no effect; 0.1: subtle ones)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    per_pair = a.per_effect if a.per_pair is None else a.per_pair
    jobs = [(name, a.seed + 100 * i + k, a.duration, a.scale) for i, name in enumerate(CLASSES)
            for k in range(per_pair if name in PAIRS else a.per_effect)]
    rows = run_timed(run_one, jobs, a.workers, "MuJoCo study", "recordings", "flying and diagnosing")
    a.out.mkdir(parents=True, exist_ok=True)
    named = sorted({r["named"] for r in rows} | {"nothing"})
    with (a.out / "confusion.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true \\ named", *named])
        for name in CLASSES:
            w.writerow([name, *(sum(r["true"] == name and r["named"] == n for r in rows) for n in named)])
    with (a.out / "params.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true_effect", "seed", "named", "param", "true", "estimate", "ci95_lo", "ci95_hi", "rel_error",
                    "inside_ci95"])
        for r in rows:
            for p in r["params"]:
                w.writerow([r["true"], r["seed"], r["named"], p["param"], f"{p['true']:.6g}", f"{p['estimate']:.6g}",
                            f"{p['lo']:.6g}", f"{p['hi']:.6g}", f"{(p['estimate'] - p['true']) / p['true']:+.4f}",
                            p["inside"]])
    line = (f"python -m hopplan.engines.study {a.out} --per-effect {a.per_effect} --per-pair {per_pair} "
            f"--duration {a.duration:g} --seed {a.seed} --scale {a.scale:g}")
    lines = summary(rows, line, a.duration, a.seed, a.scale)
    (a.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
