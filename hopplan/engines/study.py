"""The diagnosis's blind study on recordings from the MuJoCo engine (issue 10): held-out data.

`python -m hopplan.engines.study results/diagnose/mujoco [--per-effect N] [--per-pair M] [--duration S] [--seed K]
[--signature LO,HI] [--measure SPEC] [--problem FILE] [--engine SPEC] [--command START,RELEASE,RATE]
[--drop COLUMNS] [--every-pair]`
flies each class (single effects and PAIRS of them; with `--every-pair`, instead every pair of
the single effects) in MuJoCo (engines/mujoco.py) with the diagnosis study's own random draws
(diagnose study `draw`: each effect clearly present), measures it with random testbed
artefacts (50-120 Hz, stamps jittering up to 1 ms, up to 3 % dropped cells, mocap noise
0.5-2 mm and 0.003-0.01 rad, the quantised encoder), diagnoses it as `hopplan diagnose`
does, and writes confusion.csv, params.csv and summary.md. Two classes must name nothing:
nominal runs, and runs whose servo has other PD gains (q4 is recorded, so the joint's
replay absorbs them). servo_slowdown is not studied: the engine's servo is a PD loop.
Three classes are physics outside the diagnosis's library (`OUTSIDE`: a bowl-shaped table,
stiction, a tracked frame offset from the body's CoM), drawn at full size: their right answer
is "unexplained" (an unexplained mismatch, nothing named), in the right place (`located`).

Each concealed effect's size against the recording's noise is measured (`Signature`) and
shown per recording: the SIGNATURE is the peak, over the recorded channels (AB1's and AB2's x,
y, theta, and the encoder's q4; not q4_cmd, which has no noise) and the recording's sample
instants, of |the exact recording of the flight with the effect - that of the same flight
without it|, each channel in units of its noise (the recording's drawn mocap sigma; q4: an
encoder step / sqrt 12, its quantisation), the two flown in MuJoCo from the same rest with
the same command and read as a perfect instrument would (`mujoco.exact_columns`). A pair's
effects are each measured alone. It is one definition for every class: a peak, not a
chi-square (a drift of 2 x the noise held over 8 s is plain to a fit of 1 000 samples).
With `--signature LO,HI` (the subtle study: 5,20, issue 10's "5-20x the noise") each
library effect is then sized to a signature drawn uniformly in [LO, HI]: its draw scaled
toward no effect (`shrink`; a spring made more compliant at the same damping ratio) by the
factor that lands it there (`Signature.sized`: a few flights), its direction and shape kept;
other servo gains and the physics outside the library are flown as drawn. With `--measure SPEC`
(`hopplan synth`'s, e.g. rate_hz:30) every recording is measured so instead (the draws of
effects unchanged): the measurement studies, beyond the drawn ranges. With `--problem FILE`
another configuration's vehicles are flown (the paper's Ames one: its own bounds for the draws).
With `--engine SPEC` every flight has one of the engine's own effects too, not scored: another
engine's choices (soft_weld=time_constant_s:0.02, MuJoCo's default weld: a grasp that gives).
With `--command START,RELEASE,RATE` every joint is flown from START to a release at RELEASE [deg]
at RATE [deg/s] instead of the problem's nominal command (the paper's NPS runs released at 60, 45
and 30 deg), and diagnosed against the problem file as it is: the recording's header gives the angles. With
`--drop q4` (or q4_cmd, or both) every recording is written without those joint columns.
"""

from __future__ import annotations

import argparse
import cmath
import csv
import itertools
import math
import tempfile
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from hopplan.commands import default_command
from hopplan.diagnose.effects import Effect
from hopplan.diagnose.study import PROBLEM, confusion_table, draw, exactly_right, first_right, outcome
from hopplan.engines.mujoco import (
    ENGINE_EFFECTS,
    OUTSIDE_LIBRARY,
    POSES,
    REST_S,
    Measurement,
    exact_columns,
    fly,
    parse_effect,
    parse_measurement,
    synthesize,
    world_of,
)
from hopplan.errors import InputError
from hopplan.model import HopModel
from hopplan.problem import Problem, load_problem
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
# `--every-pair`: every pair of the library's single classes, those a testbed is not known to show
# together too (the search's shortlist is tried on partners it would rank low).
EVERY_PAIR = tuple(f"{a}+{b}" for a, b in itertools.combinations([x for x in SINGLES if x not in NOTHING], 2))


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


def draw_effects(name: str, rng: np.random.Generator, model: HopModel) -> list:
    """The class's effects: the diagnosis study's draw, or other servo gains (the engine's own)."""
    if name in OUTSIDE:
        return draw_outside(name, rng)
    if name == "servo_gains":
        return [("servo_gains", {"kp": float(rng.uniform(100.0, 220.0)), "kd": float(rng.uniform(5.0, 12.0))})]
    return draw(name, rng, model)


def noise_sigmas(model: HopModel, measurement: Measurement) -> dict[str, float]:
    """Each signature channel's noise [its SI unit]: the mocap's drawn sigma for the poses, the
    encoder's quantisation (a step / sqrt 12) for q4."""
    sigma = {name: measurement.position_noise_m if name[-1] in "xy" else measurement.angle_noise_rad
             for names in POSES.values() for name in names}
    return {**sigma, "q4": math.radians(model.problem.servo.encoder_resolution_deg) / math.sqrt(12.0)}


class Signature:
    """How large effects are against a recording's noise: the peak over the recorded channels (the
    six pose channels and q4; not q4_cmd, which has no noise) and the recording's sample instants
    of |the exact recording with the effects - the same without them|, each channel in units of its
    noise (`noise_sigmas`). Both are flown in MuJoCo with the same command from the same rest, and
    read as a perfect instrument would (`mujoco.exact_columns`)."""

    def __init__(self, model: HopModel, measurement: Measurement, duration_s: float, engine: tuple = ()) -> None:
        self.model, self.duration_s, self.engine = model, duration_s, engine
        self.command = default_command(model.problem)
        self.sigma = noise_sigmas(model, measurement)
        self.instants = np.arange(0.0, REST_S + duration_s + 1e-9, 1.0 / measurement.rate_hz)
        self.nominal = self._columns([])

    def _columns(self, effects: list) -> dict[str, np.ndarray]:
        world = world_of([*self.engine, *effects])
        flight = fly(self.model, self.command, world, duration_s=self.duration_s)
        return exact_columns(self.command, flight, world, self.instants)

    def of(self, effects: list) -> tuple[float, str]:
        """(peak deviation in noise units, the channel where it is) of `effects` against none."""
        cols = self._columns(effects)
        z = {k: float(np.max(np.abs(cols[k] - self.nominal[k]))) / s for k, s in self.sigma.items()}
        channel = max(z, key=z.get)
        return z[channel], channel

    def sized(self, effect: Effect, values: dict[str, float], target: float) -> tuple[dict[str, float], float, str]:
        """`values` shrunk (or grown) by a factor (`shrink`) until the effect's signature is `target`
        (within 2 %; else the nearest of 10 flights; the parameters held within their bounds): (values,
        signature, channel). Secant steps on the log-log line through the last two flights, halving
        (in log) the bracket where a step would leave it (a ringing's peak need not grow smoothly)."""
        s, (lo, hi) = 1.0, _shrink_range(effect, values)
        z, channel = self.of([(effect, values)])
        best = (s, z, channel)
        below, above = lo, hi  # the bracket: the largest factor seen below the target, the smallest above
        last = None
        for _ in range(10):
            if z == 0.0 or abs(z / target - 1.0) < 0.02:
                break
            if z < target:
                below = s
            else:
                above = s
            power = 1.0  # the signature's power law in the factor, from the last two flights
            if last is not None and last[1] > 0.0 and last[0] != s and last[1] != z:
                power = min(max(math.log(z / last[1]) / math.log(s / last[0]), 0.3), 3.0)
            step = s * (target / z) ** (1.0 / power)
            if not below < step < above:
                step = math.sqrt(below * above)  # halve the bracket (the range's ends at first)
            if step == s:
                break
            last = (s, z)
            s = step
            z, channel = self.of([(effect, shrink(effect, values, s))])
            if z > 0.0 and (best[1] == 0.0 or abs(math.log(z / target)) < abs(math.log(best[1] / target))):
                best = (s, z, channel)
        return shrink(effect, values, best[0]), best[1], best[2]


def shrink(effect: Effect, values: dict[str, float], s: float) -> dict[str, float]:
    """The effect `s` times as large: each parameter s times as far from its "no effect" value; a
    spring (no finite such value: rigid is k = inf) s times as compliant, its damping ratio kept
    (k / s, c / sqrt s)."""
    if effect.name == "coupling_compliance":
        return {"k": values["k"] / s, "c": values["c"] / math.sqrt(s)}
    return {p.name: p.null + s * (values[p.name] - p.null) for p in effect.params}


def _shrink_range(effect: Effect, values: dict[str, float]) -> tuple[float, float]:
    """The factors s about 1 (to within 12 %) for which `shrink` keeps every parameter within its bounds."""
    grid = np.geomspace(1e-4, 1e4, 161)  # grid[80] = 1: the draw itself
    ok = [all(p.lo <= shrink(effect, values, float(f))[p.name] <= p.hi for p in effect.params) for f in grid]
    lo = hi = 80
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    while hi < grid.size - 1 and ok[hi + 1]:
        hi += 1
    return float(grid[lo]), float(grid[hi])


def sized(effects: list, rng: np.random.Generator, model: HopModel, measurement: Measurement, duration_s: float,
          band: tuple[float, float] | None, engine: tuple = ()) -> tuple[list, list[tuple[str, float, str]]]:
    """The effects and each one's signature: (effects, [(label, signature, channel)]). With `band`
    (lo, hi), each library effect is sized alone to a signature drawn uniformly in that band (a
    pair's two each to their own); other servo gains and the physics outside the library are
    flown as drawn (their signature is measured all the same). `engine`: the engine's own effects
    every flight has (the nominal's too)."""
    sig = Signature(model, measurement, duration_s, engine)
    out, sizes = [], []
    for effect, values in effects:
        if band is None or isinstance(effect, str):
            z, channel = sig.of([(effect, values)])
        else:
            values, z, channel = sig.sized(effect, values, float(rng.uniform(*band)))
        out.append((effect, values))
        sizes.append((effect if isinstance(effect, str) else effect.label, z, channel))
    return out, sizes


def commanded(problem: Problem, command: tuple[float, float, float]) -> Problem:
    """`problem` with another nominal command: (start angle [deg], release angle [deg], release rate
    [deg/s]) in its [defaults.simulate], checked as a problem file's are (pydantic's ValidationError)."""
    start, release, rate = command
    simulate = {**problem.defaults.simulate.model_dump(), "start_angle_deg": start, "release_angle_deg": release,
                "release_rate_deg_s": rate}
    return Problem.model_validate({**problem.model_dump(), "defaults": {**problem.defaults.model_dump(),
                                                                       "simulate": simulate}})


def run_one(name: str, seed: int, duration_s: float, band: tuple[float, float] | None = None,
            measure: str | None = None, problem: Path = PROBLEM, engine: str | None = None,
            command: tuple[float, float, float] | None = None, drop: tuple[str, ...] = ()) -> dict:
    """Fly one recording of class `name` of `problem`'s vehicles in MuJoCo (each effect sized to a
    signature in `band`, or as drawn; the engine's own effect `engine`, a spec such as
    soft_weld=time_constant_s:0.02, in every flight, not scored), measure it with drawn artefacts
    (or those of the spec `measure`, `mujoco.parse_measurement`), diagnose it blind, score it. With
    `command` (`commanded`), the joint is flown so instead of the problem's nominal command; the
    recording is diagnosed against the problem file as it is (its header says the angles). `drop`:
    joint columns left out of the recording (q4: the joint predicted from q4_cmd by the problem's
    servo model; both: poses only)."""
    from hopplan.diagnose import diagnose
    from hopplan.io.recording import read_recording, write_recording

    model = HopModel(load_problem(problem))
    flown = model if command is None else HopModel(commanded(model.problem, command))
    rng = np.random.default_rng(seed)
    effects = draw_effects(name, rng, model)
    measurement = draw_measurement(rng)  # drawn all the same: the same effects with or without `measure`
    if measure is not None:
        measurement = parse_measurement(measure)
    base = () if engine is None else (parse_effect(engine, model),)
    effects, sizes = sized(effects, rng, flown, measurement, duration_s, band, base)  # the draws above as before
    cols, meta = synthesize(flown, [*base, *effects], seed, duration_s=duration_s, measurement=measurement)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"mujoco_{name}_{seed}.csv"
        write_recording(path, {k: v for k, v in cols.items() if k not in drop}, meta)
        d = diagnose(read_recording(path), model, workers=1)  # the study runs recordings side by side
    row = outcome(d, name, seed, effects, nothing=(*NOTHING, *OUTSIDE))  # neither may name an effect
    if name in OUTSIDE:
        row["located"] = row["named"] == "unexplained" and located(name, effects, row["where"])
    return {**row, "rate_hz": measurement.rate_hz, "signature": sizes,
            "position_mm": measurement.position_noise_m * 1e3, "reduced_chi2": d.nominal.chi2 / d.nominal.n}


def summary(rows: list[dict], argv_line: str, duration_s: float, seed: int,
            band: tuple[float, float] | None, measure: str | None = None, problem: str = PROBLEM.stem,
            engine: str | None = None, classes: tuple[str, ...] = CLASSES,
            command: tuple[float, float, float] | None = None, drop: tuple[str, ...] = ()) -> list[str]:
    """summary.md's lines: the counts, the confusion table (of `classes`), the parameter errors."""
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
             f"{problem}, seeds from {seed}, {_sizes(band)})", "",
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
             "dropped cells, 0.5-2 mm and 0.003-0.01 rad mocap noise, the encoder at 0.088 deg" if measure is None
             else f"- every recording measured as {_measured(parse_measurement(measure))}, the encoder at 0.088 deg",
             *([] if engine is None else [f"- every flight (its effects' signatures' too) with the engine's {engine}"]),
             *([] if command is None else [f"- every flight commanded from {command[0]:g} deg to a release at "
                                           f"{command[1]:g} deg at {command[2]:g} deg/s (the problem's nominal "
                                           "command otherwise), diagnosed against the problem file as it is"]),
             *([] if not drop else [f"- every recording without its {' and '.join(drop)} column"
                                    f"{'s' if len(drop) > 1 else ''} ({DROPPED[frozenset(drop)]})"]),
             f"- {SIGNATURE_LINE}; per library class (min-max): "
             + "; ".join(f"{k} {min(v):.3g}-{max(v):.3g}" for k, v in _signatures(rows).items()), "",
             "Confusion (rows: concealed; columns: named):", "", *confusion_table(rows, classes), "",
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
    lines += ["", "| class | seed | signature [x noise] (channel) | named | alternatives | nominal chi2/N | "
              "unexplained: where |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['true']} | {r['seed']} | {_signature(r['signature'])} | {r['named']} | "
              f"{', '.join(r['alternatives']) or '-'} | {r['reduced_chi2']:.3g} | {_where(r['where'])} |" for r in rows]
    lines += ["", f"Regenerate: {argv_line}"]
    return lines


SIGNATURE_LINE = ("signature: the peak over the pose channels and q4, at the recording's sample instants, of the "
                  "exact recording with the effect less the same flight without it, in units of that channel's "
                  "noise (the drawn mocap sigma; q4: an encoder step / sqrt 12)")


def _measured(m: Measurement) -> str:
    """A fixed measurement, in words."""
    return (f"{m.rate_hz:g} Hz, stamps jittering up to {m.jitter_s * 1e3:g} ms, {m.drop_fraction:.0%} dropped cells, "
            f"{m.position_noise_m * 1e3:g} mm and {m.angle_noise_rad:g} rad mocap noise")


def _sizes(band: tuple[float, float] | None) -> str:
    """How the study's effects were sized, for its title."""
    if band is None:
        return "effects at the diagnosis study's draws"
    return f"each library effect sized to a signature drawn uniformly in {band[0]:g}-{band[1]:g} x the noise"


def _signatures(rows: list[dict]) -> dict[str, list[float]]:
    """Each library effect's signatures over the study (label's name: the vehicle left out)."""
    out: dict[str, list[float]] = {}
    for r in rows:
        if r["true"] in (*NOTHING, *OUTSIDE):
            continue
        for label, z, _ in r["signature"]:
            out.setdefault(label.split("(")[0], []).append(z)
    return dict(sorted(out.items()))


def _signature(sizes: list[tuple[str, float, str]]) -> str:
    """'12.1 (ab2_x)' for one effect; 'table_tilt 12.1 (ab2_x), drag 6.0 (ab1_y)' for a pair; '-' for none."""
    if len(sizes) == 1:
        return f"{sizes[0][1]:.3g} ({sizes[0][2]})"
    return ", ".join(f"{label} {z:.3g} ({channel})" for label, z, channel in sizes) or "-"


def _where(where: dict | None) -> str:
    """'coast 3.1-11.0 s, AB1 and AB2' for an unexplained mismatch, '-' otherwise."""
    if where is None:
        return "-"
    return f"{'+'.join(where['phases'])} {where['t_start']:.1f}-{where['t_end']:.1f} s, {' and '.join(where['bodies'])}"


def _command(text: str) -> tuple[float, float, float]:
    """'90,60,30' -> (90.0, 60.0, 30.0): start and release angle [deg], release rate [deg/s]."""
    try:
        start, release, rate = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give START,RELEASE,RATE in deg and deg/s, e.g. 90,60,30") from None
    return start, release, rate


DROPPED = {frozenset({"q4"}): "the joint predicted from q4_cmd through the problem's servo model",
           frozenset({"q4_cmd"}): "the measured q4 replayed, the servo's own test not made",
           frozenset({"q4", "q4_cmd"}): "poses only: q4 reconstructed from the bodies' relative pose"}


def _dropped(text: str) -> tuple[str, ...]:
    """'q4' or 'q4_cmd' or 'q4,q4_cmd': the joint columns a recording is written without."""
    names = tuple(dict.fromkeys(x.strip() for x in text.split(",")))
    if not names or not set(names) <= {"q4", "q4_cmd"}:
        raise argparse.ArgumentTypeError(f"{text!r}: give q4, q4_cmd or q4,q4_cmd")
    return names


def _band(text: str) -> tuple[float, float]:
    """'5,20' -> (5.0, 20.0): a signature band, 0 < LO <= HI."""
    try:
        lo, hi = (float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give LO,HI, e.g. 5,20") from None
    if not 0.0 < lo <= hi < math.inf:
        raise argparse.ArgumentTypeError(f"{text!r}: give 0 < LO <= HI")
    return lo, hi


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--per-effect", type=int, default=2)
    ap.add_argument("--per-pair", type=int, default=None, help="recordings of each pair class (default: --per-effect)")
    ap.add_argument("--duration", type=float, default=10.0, help="run length after the rest segment [s]")
    ap.add_argument("--seed", type=int, default=5000)
    ap.add_argument("--signature", type=_band, default=None, metavar="LO,HI",
                    help="size each library effect to a signature drawn uniformly in LO-HI x the noise "
                         "(5,20: subtle ones); default: the diagnosis study's draws as they are")
    ap.add_argument("--measure", default=None, metavar="SPEC",
                    help="every recording measured so (hopplan synth's --measure, e.g. rate_hz:30,position_mm:0.1) "
                         "instead of with drawn artefacts")
    ap.add_argument("--problem", type=Path, default=PROBLEM, help="problem file whose vehicles are flown "
                                                                   "(default: problems/nps_fss_s3.toml)")
    ap.add_argument("--engine", default=None, metavar="SPEC",
                    help="an engine effect in every flight, not scored (e.g. soft_weld=time_constant_s:0.02: "
                         "MuJoCo's default weld, a grasp that gives)")
    ap.add_argument("--command", type=_command, default=None, metavar="START,RELEASE,RATE",
                    help="fly every recording from START to a release at RELEASE [deg] at RATE [deg/s] instead of "
                         "the problem's nominal command (e.g. 90,60,30: the paper's other release angles)")
    ap.add_argument("--drop", type=_dropped, default=(), metavar="COLUMNS",
                    help="joint columns left out of every recording: q4 (the joint predicted from q4_cmd by the "
                         "problem's servo model), q4_cmd, or q4,q4_cmd (poses only)")
    ap.add_argument("--every-pair", action="store_true",
                    help="every pair of the single effects (--per-pair recordings each) instead of the classes")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    try:
        problem = load_problem(a.problem)  # a bad file stops here, before any flight
    except InputError as e:
        ap.error(str(e))
    if a.measure is not None:
        try:
            parse_measurement(a.measure)  # a bad spec stops here, before any flight
        except InputError as e:
            ap.error(str(e))
    if a.engine is not None:
        try:
            if parse_effect(a.engine, HopModel(problem))[0] not in ENGINE_EFFECTS:
                ap.error(f"--engine {a.engine}: give one of the engine's own effects ({', '.join(ENGINE_EFFECTS)})")
        except InputError as e:
            ap.error(str(e))
    if a.command is not None:
        try:
            commanded(problem, a.command)
        except ValidationError as e:
            ap.error(f"--command {','.join(f'{v:g}' for v in a.command)}: {e.errors()[0]['msg']}")
    per_pair = a.per_effect if a.per_pair is None else a.per_pair
    classes = EVERY_PAIR if a.every_pair else CLASSES
    jobs = [(name, a.seed + 100 * i + k, a.duration, a.signature, a.measure, a.problem, a.engine, a.command, a.drop)
            for i, name in enumerate(classes) for k in range(per_pair if "+" in name else a.per_effect)]
    rows = run_timed(run_one, jobs, a.workers, "MuJoCo study", "recordings", "flying and diagnosing")
    a.out.mkdir(parents=True, exist_ok=True)
    named = sorted({r["named"] for r in rows} | {"nothing"})
    with (a.out / "confusion.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true \\ named", *named])
        for name in classes:
            w.writerow([name, *(sum(r["true"] == name and r["named"] == n for r in rows) for n in named)])
    with (a.out / "params.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["true_effect", "seed", "named", "param", "signature", "true", "estimate", "ci95_lo", "ci95_hi",
                    "rel_error", "inside_ci95"])
        for r in rows:
            size = {label: z for label, z, _ in r["signature"]}
            for p in r["params"]:
                w.writerow([r["true"], r["seed"], r["named"], p["param"], f"{size[p['param'].rsplit('.', 1)[0]]:.3g}",
                            f"{p['true']:.6g}", f"{p['estimate']:.6g}", f"{p['lo']:.6g}", f"{p['hi']:.6g}",
                            f"{(p['estimate'] - p['true']) / p['true']:+.4f}", p["inside"]])
    line = (f"python -m hopplan.engines.study {a.out} --per-effect {a.per_effect} --per-pair {per_pair} "
            f"--duration {a.duration:g} --seed {a.seed}"
            + ("" if a.signature is None else f" --signature {a.signature[0]:g},{a.signature[1]:g}")
            + ("" if a.measure is None else f" --measure {a.measure}")
            + ("" if a.problem == PROBLEM else f" --problem {a.problem}")
            + ("" if a.engine is None else f" --engine {a.engine}")
            + ("" if a.command is None else f" --command {','.join(f'{v:g}' for v in a.command)}")
            + ("" if not a.drop else f" --drop {','.join(a.drop)}")
            + (" --every-pair" if a.every_pair else ""))
    lines = summary(rows, line, a.duration, a.seed, a.signature, a.measure, a.problem.stem, a.engine, classes,
                    a.command, a.drop)
    (a.out / "summary.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
