"""The blind study of the diagnosis: synthetic recordings with random concealed effects.

`python -m hopplan.diagnose.study results/diagnose [--per-effect N] [--duration S] [--seed K]`
writes confusion.csv (true effect vs named effect), params.csv (recovered parameters,
their 95 % intervals, errors), and summary.md; it starts with an estimate line and shows a
progress bar on the terminal (hopplan.progress). The random draws (`draw`) are the same
ones the tests use: each effect sized to be clearly present, random signs and seeds.
Two classes must name nothing: nominal runs, and nominal runs with a stiff but not rigid
grasp and q6 (the kind of imperfection any other engine has).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

import numpy as np

from hopplan.diagnose.effects import IMPERFECT_ENGINE, LIBRARY, NAMES, Effect
from hopplan.model import HopModel
from hopplan.problem import load_problem
from hopplan.progress import run_timed

PROBLEM = Path(__file__).resolve().parents[2] / "problems" / "nps_fss_s3.toml"


def draw(name: str, rng: np.random.Generator, model: HopModel) -> list[tuple[Effect, dict[str, float]]]:
    """Random values of the study class `name`: an effect of the library (one of its variants,
    e.g. a vehicle, at random) at its `Effect.draw`, clearly above the noise; 'a+b': a pair, each
    drawn so; 'nominal': none; 'engine_imperfection': what any other engine has
    (`effects.IMPERFECT_ENGINE`)."""
    if "+" in name:
        return [e for part in name.split("+") for e in draw(part, rng, model)]
    if name == "nominal":
        return []
    if name == "engine_imperfection":
        return [(e, {k: float(v) for k, v in d(rng, e).items()}) for e, d in IMPERFECT_ENGINE]
    variants = [e for e in LIBRARY if e.name == name]
    e = variants[int(rng.choice(len(variants)))] if len(variants) > 1 else variants[0]
    e = e.bounded(model)
    return [(e, e.sample(rng))]


STUDIED = ("nominal", "engine_imperfection", *NAMES)
NOTHING = ("nominal", "engine_imperfection")  # recordings that must name no effect


def expected(name: str) -> str:
    """What the diagnosis should name for the study class `name`."""
    return "nothing" if name in NOTHING else name


def exactly_right(named: str, want: str) -> bool:
    """`named` is what a recording should name (`expected`: 'a+b' for a pair, in either order) and nothing more."""
    return sorted(named.split("+")) == sorted(want.split("+"))


def first_right(named: str, want: str) -> bool:
    """The first effect `named` is one of what the recording should name (`expected`)."""
    return named.split("+")[0] in want.split("+")


def run_one(name: str, seed: int, duration_s: float, folder: Path | None = None) -> dict:
    """Synthesize one recording with effect `name`, diagnose it blind, score it."""
    from hopplan.diagnose import diagnose
    from hopplan.diagnose.synth import synthesize
    from hopplan.io.recording import read_recording, write_recording

    model = HopModel(load_problem(PROBLEM))
    rng = np.random.default_rng(seed)
    effects = draw(name, rng, model)
    cols, meta = synthesize(model, effects, seed, duration_s=duration_s)
    with tempfile.TemporaryDirectory() as scratch:  # a private folder: parallel runs never share a file
        path = (folder or Path(scratch)) / f"study_{name}_{seed}.csv"
        write_recording(path, cols, meta)
        d = diagnose(read_recording(path), model, workers=1)  # the study runs recordings side by side
    return outcome(d, name, seed, effects)


def outcome(d, name: str, seed: int, effects: list[tuple[Effect, dict[str, float]]], *,
            nothing: tuple[str, ...] = NOTHING) -> dict:
    """One study row: what the diagnosis `d` named for a recording of class `name` ("unexplained":
    an unexplained mismatch, with where it is), and each concealed parameter's estimate and 95 %
    interval against its true value (none for the classes in `nothing`, whose recordings must
    name no effect)."""
    judged = d.judged
    concealed = {getattr(e, "label", e) for e, _ in effects}  # (the MuJoCo study's own physics are names)

    def shown(label: str) -> str:
        """An effect's label as the study's class names it; one on another vehicle than the concealed
        one's keeps its vehicle (AB1's mass named for AB2's is no right answer)."""
        return label.split("(")[0] if label in concealed or "(" not in label else label

    named = "unexplained" if judged.kind == "unexplained" else "+".join(map(shown, d.named)) or "nothing"
    row = {"true": name, "seed": seed, "named": named,
           "alternatives": [" + ".join(map(shown, a.split(" + "))) for a in d.alternatives],
           "params": [], "where": None if judged.where is None else judged.where.to_json()}
    for effect, values in ([] if name in nothing else effects):
        if effect.label not in d.chosen.values:
            continue
        for p, v in values.items():
            est = d.chosen.values[effect.label][p]
            lo, hi = d.chosen.ci95[effect.label][p]
            row["params"].append({"param": f"{effect.label}.{p}", "true": v, "estimate": est, "lo": lo,
                                  "hi": hi, "inside": bool(lo <= v <= hi)})
    return row


def confusion_table(rows: list[dict], classes: tuple[str, ...] = STUDIED) -> list[str]:
    """The confusion matrix as markdown lines: rows the concealed class, columns what was named."""
    named = sorted({r["named"] for r in rows} | {"nothing"})
    out = ["| concealed | " + " | ".join(named) + " |", "|---|" + "---|" * len(named)]
    for name in classes:
        counts = [sum(r["true"] == name and r["named"] == n for r in rows) for n in named]
        out.append(f"| {name} | " + " | ".join(str(c) if c else "." for c in counts) + " |")
    return out


def main(argv: list[str] | None = None) -> None:
    """Run the study (`--per-effect` recordings of each class) and write confusion.csv, params.csv, summary.md."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--per-effect", type=int, default=6)
    ap.add_argument("--duration", type=float, default=10.0, help="run length after the rest segment [s]")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    jobs = [(name, a.seed + 100 * i + k, a.duration) for i, name in enumerate(STUDIED) for k in range(a.per_effect)]
    rows = run_timed(run_one, jobs, a.workers, "diagnosis study", "recordings", "diagnosing")
    a.out.mkdir(parents=True, exist_ok=True)
    _write_confusion(a.out / "confusion.csv", rows)
    _write_params(a.out / "params.csv", rows)
    lines = [*_summary(rows, a.duration, a.seed),
             f"Regenerate: python -m hopplan.diagnose.study {a.out} --per-effect {a.per_effect} "
             f"--duration {a.duration:g} --seed {a.seed}"]
    (a.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def _write_confusion(path: Path, rows: list[dict]) -> None:
    """Counts of each concealed class (rows) against what was named (columns)."""
    named = sorted({r["named"] for r in rows} | {"nothing"})
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true \\ named", *named])
        for name in STUDIED:
            w.writerow([name, *(sum(r["true"] == name and r["named"] == n for r in rows) for n in named)])


def _write_params(path: Path, rows: list[dict]) -> None:
    """Every recovered parameter: truth, estimate, 95 % interval, relative error."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true_effect", "seed", "named", "param", "true", "estimate", "ci95_lo", "ci95_hi",
                    "rel_error", "inside_ci95"])
        for r in rows:
            for p in r["params"]:
                w.writerow([r["true"], r["seed"], r["named"], p["param"], f"{p['true']:.6g}", f"{p['estimate']:.6g}",
                            f"{p['lo']:.6g}", f"{p['hi']:.6g}", f"{(p['estimate'] - p['true']) / p['true']:+.4f}",
                            p["inside"]])


def _summary(rows: list[dict], duration_s: float, seed: int) -> list[str]:
    """summary.md's lines: the scores, the confusion table, the parameter errors."""
    right = sum(first_right(r["named"], expected(r["true"])) for r in rows)
    exact = sum(exactly_right(r["named"], expected(r["true"])) for r in rows)
    flagged = sum(not first_right(r["named"], expected(r["true"])) and r["true"] in r["alternatives"] for r in rows)
    params = [p for r in rows for p in r["params"]]
    inside = sum(p["inside"] for p in params)
    med: dict[str, list[float]] = {}
    for p in params:
        med.setdefault(p["param"].split(".")[0].split("(")[0] + "." + p["param"].split(".")[1], []).append(
            abs(p["estimate"] - p["true"]) / abs(p["true"]))
    lines = [f"# Diagnosis study: {len(rows)} synthetic recordings ({duration_s:g} s after a 1 s rest, "
             f"nps_fss_s3, seeds from {seed})", "",
             f"- first named effect right: {right}/{len(rows)}; "
             f"exactly right (nothing more named): {exact}/{len(rows)}; of the others, named with the true "
             f"effect reported as explaining it almost as well (an alternative): {flagged}/{len(rows) - right}",
             f"- true parameter inside its 95 % interval: {inside}/{len(params)}",
             "- engine_imperfection: nominal runs with a stiff, not rigid, grasp and q6 (q5 and q6 springs, k "
             "1000-5000 N m/rad each); they must name nothing",
             "- coupling_compliance (k 4-40 N m/rad, log-uniform: a grasp soft enough to ring visibly) is fitted "
             "only where AB2's heading stays out of its band after the forward search of the other candidates", "",
             "Confusion (rows: concealed effect; columns: named):", "",
             *confusion_table(rows), "",
             "| parameter | median relative error | max relative error |", "|---|---|---|"]
    lines += [f"| {k} | {np.median(v):.2%} | {np.max(v):.2%} |" for k, v in sorted(med.items())]
    return [*lines, "", "Confusion matrix: confusion.csv; every recovered parameter: params.csv."]


if __name__ == "__main__":
    main()
