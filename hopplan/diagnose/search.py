"""Search the effect library for what explains a recording, and say so: `diagnose`.

Every applicable effect is fitted alone and scored by BIC = chi2 + k ln N with the measured
noise. A stepwise forward search adds a second effect to the best one (the next few by BIC, and
always an effect fitted on demand), and further ones while the chosen model still misses the
recording beyond its noise and one more effect is again significant. An effect is named only
when it lowers BIC by a margin, removes a share of the nominal model's excess misfit, and a
parameter's 95 % interval excludes its "no effect" value, so that a real engine's small
imperfections are not named. A slow effect (`Effect.on_demand`: a ringing ODE) is fitted only
where its channel is still out of its band after the search of the others. Another fit without
the named effects within AMBIGUOUS_DBIC of the named one (its chi-square counted in units of the
misfit's dispersion: the quasi-likelihood BIC, which also picks the best of each size) explains
the recording about as well: it is reported as an alternative. The verdict
(`verdict.judge`) names the chosen effects only where their model explains the recording within
its noise; otherwise, or where nothing is chosen and the nominal model misses, it is an
"unexplained mismatch" with where, which channels, what shape and the best candidates.

Where only q4_cmd is recorded, the joint is the command flown through the servo model, and the
servo's joint moves with the load it meets: a soft q6 spring moved MuJoCo's by 0.1-0.4 deg, a
mass error or a late parting by a few hundredths. So the search runs again with the servo flown
under the physics and masses of the search's best (`_loaded`) where that moves the joint, until
the answer's load is the joint's (at most MAX_SEARCHES searches).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from hopplan.diagnose.effects import LIBRARY, Effect, Scenario
from hopplan.diagnose.fit import Bar, Fit, Hypothesis, fit, interval, predict, predicted, profiled, starts_of
from hopplan.diagnose.locate import MODEL_WINDOW, Mismatch, accuracy, locate, rms
from hopplan.diagnose.prepare import JOINT, Prepared, prepare
from hopplan.diagnose.verdict import NoiseTest, Verdict, described, judge, noise_test
from hopplan.diagnose.workers import Fitter, Job, available_cores
from hopplan.io.recording import Recording
from hopplan.model import HopModel
from hopplan.scenario import Physics

SIGNIFICANT_DBIC = 25.0  # an effect must lower BIC by at least this much, and by
SIGNIFICANT_PER_SAMPLE = 0.05  # this much per residual (a real engine's small misfit is spread wide) ...
SIGNIFICANT_FRACTION = 0.15  # ... and remove this fraction of the nominal model's excess misfit
PAIR_SHORTLIST = 3  # the forward search tries the best single with the next best few
# ... or, where the best single is slow (a spring), with the next two: one is often the look-alike
# it replaces (a release impulse), the other what was there beside it (a tilt).
SLOW_SHORTLIST = 2
GROW_PARENTS = 2  # beyond a pair, it adds one more effect to each of the best few fits of the last size
AMBIGUOUS_DBIC = 10.0  # another single this close in BIC (per unit of the misfit's dispersion) explains the
#                       recording about as well
LOADED_JOINT_RAD = math.radians(0.01)  # the servo flown under a search's best moves q4 this far: search again
MAX_SEARCHES = 3  # so, at most this many searches


@dataclass(frozen=True, eq=False)
class Diagnosis:
    """The answer: mismatch, named effects with intervals, RMS before/after, every criterion."""

    prepared: Prepared
    mismatch: Mismatch
    nominal: Fit
    singles: tuple[Fit, ...]
    combos: tuple[Fit, ...]  # the fits of two or more effects the forward search tried
    chosen: Fit
    named: tuple[str, ...]  # the named effects' labels
    rms_before: dict[str, float]
    rms_after: dict[str, float]
    judged: Verdict
    nominal_columns: dict[str, np.ndarray] = field(repr=False)
    refit_columns: dict[str, np.ndarray] = field(repr=False)
    not_fitted: dict[str, str] = field(default_factory=dict)  # effect -> why it was not fitted
    alternatives: dict[str, float] = field(default_factory=dict)  # fit label -> its BIC above the chosen one's
    named_effects: tuple[Effect, ...] = ()  # the named effects themselves

    @property
    def verdict(self) -> str:
        """The verdict's sentence."""
        return self.judged.text

    def delta_bic(self, f: Fit) -> float:
        """A fit's BIC against the nominal model's."""
        return f.bic - self.nominal.bic

    def to_json(self) -> dict:
        """The diagnosis as the JSON that `hopplan diagnose --json` writes."""
        eff = []
        for e in self.named_effects:
            label = e.label
            params = self.chosen.values[label]
            eff.append({"name": e.name, "label": label,
                        "params": params if e.vehicle is None else {"vehicle": e.vehicle, **params},
                        "units": self.chosen.units[label],
                        "ci95": {p: interval(v) for p, v in self.chosen.ci95[label].items()},
                        "delta_bic": self.delta_bic(self.chosen),
                        "delta_bic_alone": next(self.delta_bic(f) for f in self.singles if f.label == label)})
        p = self.prepared
        return {
            "recording": p.recording.label,
            "problem": p.problem.name,
            "mismatch": self.mismatch.to_json(),
            "effects": eff,
            "rms_before": self.rms_before,
            "rms_after": self.rms_after,
            "verdict": self.verdict,
            "verdict_kind": self.judged.kind,
            "assessment": self.judged.to_json(),
            "criterion": {"name": "BIC = chi2 (noise from the rest segment) + k ln N",
                          "significant_if": f"delta_bic < -max({SIGNIFICANT_DBIC:g}, {SIGNIFICANT_PER_SAMPLE:g} N) "
                                            f"and removes "
                                            f"{SIGNIFICANT_FRACTION:.0%} of the nominal excess chi2",
                          "candidates": {f.label: {"delta_bic": self.delta_bic(f), "chi2": f.chi2, "k": f.k}
                                         for f in (self.nominal, *self.singles, *self.combos)}},
            "fits": {f.label: f.to_json() for f in (self.nominal, *self.singles, *self.combos)},
            "warnings": list(self.chosen.warnings),
            "estimated": {"toss_start_s": p.toss_start_s, "release_time_s": p.release_time_s,
                          "release_time_from": p.release_source, "joint_replayed_from": p.joint_source,
                          "stack": dataclasses.asdict(p.stack), "noise": p.sigma,
                          "rate_prior_deg_s": math.degrees(p.rate_prior_rad_s)},
            "notes": list(p.notes),
            "not_fitted": self.not_fitted,
            "alternatives": [{"name": label, "delta_bic_vs_named": d} for label, d in self.alternatives.items()],
        }


def diagnose(recording: Recording, model: HopModel, library: tuple[Effect, ...] = LIBRARY,
             workers: int | None = None) -> Diagnosis:
    """Fit every effect of `library` that the recording can show, search stepwise for more
    together, and name what improves the fit clearly. The fits of each batch run on `workers` processes (default:
    every core this process may use; a study that runs recordings side by side passes 1)."""
    # One BLAS thread: the fits' matrices are tall and narrow, and a second thread only spins (on
    # a shared 2-core machine it tripled a diagnosis's CPU time).
    with threadpool_limits(1, user_api="blas"):
        return _diagnose(recording, model, library, available_cores() if workers is None else workers)


def _diagnose(recording: Recording, model: HopModel, library: tuple[Effect, ...], workers: int) -> Diagnosis:
    nominal_prep = prepare(recording, model)
    first = d = _search(nominal_prep, library, workers)
    used = nominal_prep
    for _ in range(MAX_SEARCHES - 1):  # only q4_cmd recorded: until the answer's load is the joint's
        loaded = _loaded(d, library)
        wanted = nominal_prep if loaded is None else prepare(recording, model, loaded)
        if _joint_change(used, wanted) < LOADED_JOINT_RAD:
            return d
        if wanted is nominal_prep:  # an answer that loads nothing: the first search's, on the unloaded joint
            return first
        wanted.scans.update(used.scans)  # the slow effects' scanned starts: a start, refitted
        d, used = _search(wanted, library, workers), wanted
    return d


def _joint_change(a: Prepared, b: Prepared) -> float:
    """How far apart two preparations' joints are from the toss start on [rad]."""
    t = a.t[a.t >= a.toss_start_s]
    return float(np.max(np.abs(a.joint.values(t)[0] - b.joint.values(t)[0]))) if a is not b else 0.0


def _loaded(d: Diagnosis, library: tuple[Effect, ...]) -> tuple[str, Scenario] | None:
    """Where the joint is the command through the servo model: the search's best (named, or the
    best not named) and the physics and masses of its scenario, which the servo meets; None where
    it has none (or the joint was measured)."""
    best = d.chosen if d.judged.kind == "named" else d.judged.best
    if d.prepared.joint_source != "q4_cmd" or best is None or not best.effects:
        return None
    every, _ = applicable_effects(d.prepared, library)
    s = Hypothesis(_effects_of(best, every)).scenario(np.array(best.x))
    if s.physics == Physics() and not s.masses_kg:
        return None
    return best.label, Scenario(physics=s.physics, masses_kg=s.masses_kg)


def _search(prep: Prepared, library: tuple[Effect, ...], workers: int) -> Diagnosis:
    """The diagnosis of a prepared recording: the fits, the forward search and the verdict."""
    nominal = fit(prep, Hypothesis(()))
    # The nominal model with the stack as its rest shows it: where it leaves the recording, and its
    # noise test first (the fits' correction of the stack, `fit.predicted`, would spread a coast's
    # misfit into the rest; `verdict.judge` tries it where the rest's stack fails).
    pred0 = predict(prep, Hypothesis(()).scenario(np.array(nominal.x)))
    mismatch = locate(prep, pred0)
    every, not_fitted = applicable_effects(prep, library)
    effects = [e for e in every if e.on_demand is None]
    combos: dict[frozenset[str], Fit] = {}
    with Fitter(prep, every, workers, nominal, _bar) as fitter:
        singles = tuple(fitter.fits([(Hypothesis((e,)), None) for e in effects]))
        chosen = _forward(prep, nominal, singles, effects, combos, fitter)
        # A slow effect is fitted only where the search so far leaves its channel out of its band, or
        # chooses an effect it looks like.
        so_far = _prediction(prep, chosen, effects)
        left = locate(prep, so_far)
        alike = {x for e in _effects_of(chosen, effects) for x in e.look_alikes}
        asked = [e for e in every if e.on_demand is not None
                 and (left.outside(e.on_demand.channel) or e.name in alike)]
        for e in every:
            if e.on_demand is not None and e not in asked:
                not_fitted[e.label] = (f"{e.on_demand.shows} stays in its noise band with {chosen.label}: no sign "
                                       f"of {e.on_demand.sign}")
        if asked:
            for e in asked:
                fitter.scanned(e)
            effects += asked
            # The search that follows asks for each slow effect beside the fits on the way to the
            # chosen one: fitted now, beside the slow singles (on idle workers; see Fitter.fits).
            path = _path(chosen, singles, combos, _tested(prep, chosen, effects, so_far, left).consistent)
            ahead = [*(_job(prep, one, e, effects) for one in path for e in asked),
                     *_swaps_ahead(prep, chosen, singles, combos, asked, effects)]
            singles = (*singles, *fitter.fits([(Hypothesis((e,)), None) for e in asked], ahead))
            chosen = _forward(prep, nominal, singles, effects, combos, fitter)
        pred1 = _prediction(prep, chosen, effects)
        alternatives = _alternatives((*singles, *combos.values()), chosen)
        judged = judge(prep, (nominal, pred0, mismatch), chosen, (*singles, *combos.values()),
                       lambda f: _tested(prep, f, effects, pred1 if f is chosen else None),
                       _named_text(mismatch, nominal, chosen, alternatives))
        if judged.kind != "named":  # what the search chose leaves the recording outside its noise: not named
            chosen, pred1, alternatives = nominal, pred0, {}
        final = Hypothesis(_effects_of(chosen, effects))
        if chosen.effects and not final.slow:  # a slow effect's profile refits would cost minutes
            chosen = profiled(prep, final, chosen, fitter.profile_ends)
    chosen = _widened(chosen, (*singles, *combos.values()))
    return Diagnosis(prep, mismatch, nominal, singles, tuple(combos.values()), chosen, chosen.effects,
                     rms(prep, pred0), rms(prep, pred1), judged, pred0, pred1,
                     not_fitted, alternatives, final.effects)


def applicable_effects(prep: Prepared, library: tuple[Effect, ...]) -> tuple[list[Effect], dict[str, str]]:
    """The effects of `library` that this recording can show (bounds set for its model), and why
    the others cannot be fitted (a column they need is not recorded)."""
    out, left_out = [], {}
    for e in library:
        missing = [c for c in e.needs if not any(prep.recording.has(x) for x in c.split("|"))]
        if missing:
            said = [f"neither {c.replace('|', ' nor ')} is recorded" if "|" in c else f"{c} is not recorded"
                    for c in missing]
            left_out[e.label] = f"{', '.join(said)}: {e.needs_why}"
            continue
        out.append(e.bounded(prep.model))
    return out, left_out


def significant(better: Fit, base: Fit) -> bool:
    """`better` improves on `base` clearly: BIC lower by a margin and a share of base's excess misfit,
    over every channel or over the poses alone (the noise test's; the joint's tracking misfit, which
    only a servo effect changes, can be most of the whole: on MuJoCo's PD servo 0.31 of the 0.40 per
    sample that drag alone left on a subtle drag + release delay, seed 7500, and the delay, which
    removed 64 % of the poses' excess, removed 14.7 % of the whole)."""
    def removes_share(chi2: float, base_chi2: float, base_n: int) -> bool:
        return base_chi2 - chi2 > SIGNIFICANT_FRACTION * max(base_chi2 - base_n, 0.0)

    margin = max(SIGNIFICANT_DBIC, SIGNIFICANT_PER_SAMPLE * base.n)
    return better.bic - base.bic < -margin and (removes_share(better.chi2, base.chi2, base.n)
                                                 or removes_share(better.poses[0], *base.poses))


def distinct(prep: Prepared, f: Fit, effect: Effect, effects: list[Effect]) -> bool:
    """The fit tells `effect` apart from its absence: some parameter's 95 % interval excludes
    the parameter's null value, by at least its resolution floor (times: a share of a sample),
    and the effect moves some pose by more than the model's own accuracy (`visible`). Effects
    whose absence is no finite value (a spring's stiffness) pass on significance alone."""
    checkable = [p for p in effect.params if p.null is not None]
    if not checkable:
        return True
    sample_s = float(np.median(np.diff(prep.t)))
    ci, values = f.ci95.get(effect.label, {}), f.values.get(effect.label, {})
    for p in checkable:
        lo, hi = ci.get(p.name, (math.nan, math.nan))
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo <= p.null <= hi:
            continue
        if abs(values[p.name] - p.null) >= p.floor_samples * sample_s:
            return visible(prep, f, effect, effects)
    return False


def visible(prep: Prepared, f: Fit, effect: Effect, effects: list[Effect]) -> bool:
    """Whether fit f's `effect` moves some pose channel, at the recording's samples, by more than
    the model's accuracy (`locate.MODEL_WINDOW`: what it is shown to resolve against an independent
    engine) against the same fit with that effect's parameters at their null values. Below it the
    effect cannot be told from the model's own error: with a 0.1 mm mocap a release impulse of
    1e-4 N s was named beside a table tilt, taking up the 0.08 mm the model leaves on MuJoCo."""
    hyp = Hypothesis(_effects_of(f, effects))
    x = np.array(f.x, dtype=float)
    null = x.copy()
    for i, (e, p) in enumerate(hyp.params):
        if e.label == effect.label and p.null is not None:
            null[i] = p.null
    shown, without = (predicted(prep, hyp, v) for v in (x, null))
    return any(np.nanmax(np.abs(shown[c] - without[c])) > accuracy(c, MODEL_WINDOW)
               for c in prep.channels if c != JOINT)


def _forward(prep: Prepared, nominal: Fit, singles: tuple[Fit, ...], effects: list[Effect],
             combos: dict[frozenset[str], Fit], fitter: Fitter) -> Fit:
    """The stepwise forward search: the best single where it improves clearly, then, while the best fit
    with one more effect does the same again against the one chosen so far and is told apart from
    its absence (`_step`), that fit. Pairs (`_paired`): the best single and its variants (the other
    vehicle's mass) with each of the next few, and the next few singles in pairs among themselves,
    since where two effects are both present one wrong single can beat each of them alone. Beyond a
    pair (`_grown`), and only while the chosen model still misses the recording beyond its noise
    (within it, nothing is left for another effect to explain): the best few fits of the last size,
    each with every other effect that lowers BIC alone. Where none of a size's fits is a step and
    the chosen model still misses, the chosen fit with every other effect is tried as well: a
    shortlist by BIC alone can leave out the partner (drag with a heavier AB2, whose single ranked
    12th of 15; drag beside a time offset, which alone fits at no drag). Last, what it chose less
    any effect it does not need (`_pruned`), and nothing unless each of its effects is told apart
    from its absence (a single beside an effect it cannot fit can leave the misfit so large that its
    interval is too: a release delay's, beside a table tilt); and then, of two or more, with a
    look-alike in place of an effect where that is better (`_swapped`). `combos` collects the fits
    of two or more effects (their labels -> fit), so that a second search refits none; each size's
    fits run as one batch on `fitter`."""
    best = _best(singles)
    if not significant(best, nominal):
        return nominal
    by_label = {e.label: e for e in effects}
    chosen = best
    level = _combined(prep, combos, _paired(nominal, singles, effects, best), effects, fitter)
    while level:
        top = _step(prep, chosen, level, singles, effects, combos, fitter)
        if top is None and not _tested(prep, chosen, effects).consistent:
            names = {e.name for e in _effects_of(chosen, effects)}
            wider = _combined(prep, combos, [(chosen, e) for e in effects if e.name not in names], effects, fitter)
            if {f.label for f in wider} - {f.label for f in level}:
                top = _step(prep, chosen, [*level, *wider], singles, effects, combos, fitter)
        if top is None:
            break
        chosen = top
        if _tested(prep, chosen, effects).consistent:
            break
        level = _combined(prep, combos, _grown(nominal, singles, effects, level), effects, fitter)
    chosen = _pruned(prep, chosen, singles, effects, combos, fitter)
    if not all(distinct(prep, chosen, by_label[lbl], effects) for lbl in chosen.effects):
        return nominal
    return _swapped(prep, chosen, singles, effects, combos, fitter)


def _step(prep: Prepared, chosen: Fit, level: list[Fit], singles: tuple[Fit, ...], effects: list[Effect],
          combos: dict[frozenset[str], Fit], fitter: Fitter) -> Fit | None:
    """The best fit of `level` (less any effect it does not tell apart: `_without_indistinct`) where it
    is significant against `chosen` and tells each of its effects apart from its absence, else None."""
    by_label = {e.label: e for e in effects}
    top = _best(level)
    if significant(top, chosen):
        top = _without_indistinct(prep, top, singles, effects, combos, fitter)
    if significant(top, chosen) and all(distinct(prep, top, by_label[lbl], effects) for lbl in top.effects):
        return top
    return None


def _pruned(prep: Prepared, chosen: Fit, singles: tuple[Fit, ...], effects: list[Effect],
            combos: dict[frozenset[str], Fit], fitter: Fitter) -> Fit:
    """`chosen` less the effects it does not need: while the fit without one of them is not clearly
    worse (`significant`), the best such fit (`_best`). The forward search weighs each effect it adds
    against the fit so far, never the first against those that came after: a wrong best single can
    stay beside the effects it stood in for (MuJoCo, a tilt with drag, seed 9930: a heavier AB1 led,
    drag alone was below the pairs' shortlist, and AB1's mass stayed beside drag and the tilt, whose
    pair, never tried, has the triple's BIC within 1)."""
    while len(chosen.effects) >= 2:
        weaker = [f for f in _fewer(prep, chosen, singles, effects, combos, fitter) if not significant(chosen, f)]
        if not weaker:
            break
        chosen = _best(weaker)
    return chosen


def _swapped(prep: Prepared, chosen: Fit, singles: tuple[Fit, ...], effects: list[Effect],
             combos: dict[frozenset[str], Fit], fitter: Fitter) -> Fit:
    """`chosen`, or where it has beside other effects an effect with a look-alike (`Effect.look_alikes`:
    a release impulse and a release delay are each other's, both a q6 spring's once it is fitted on
    demand) that it does not have, the same with the look-alike in its place where that is significant against
    the fit of the others and fits the recording better (`_best`); fitted either way, so that a look-alike
    about as good is reported (`_alternatives`). The pairs' shortlist ranks singles alone: beside a tilt
    on MuJoCo, a 38 ms release delay ranked fifth, and the tilt with a release impulse was named, the
    delay neither tried nor reported; and the search pairs a slow effect with the best single only: a
    tilt with a spring (held-out subtle MuJoCo seed 14600) was named a tilt and an impulse, the spring's
    single ranking below AB2's mass alone, with which it was paired."""
    lead = _effects_of(chosen, effects)
    swaps = [(e, other) for e in lead for other in effects if other not in lead and other.name in e.look_alikes]
    if len(lead) < 2 or not swaps:
        return chosen
    without = dict(zip(lead, _fewer(prep, chosen, singles, effects, combos, fitter), strict=True))
    fits = _combined(prep, combos, [(without[e], other) for e, other in swaps], effects, fitter)
    by_label = {e.label: e for e in effects}
    better = [f for f, (e, _) in zip(fits, swaps, strict=True) if significant(f, without[e])
              and all(distinct(prep, f, by_label[label], effects) for label in f.effects)]
    return _best([chosen, *better])


def _swaps_ahead(prep: Prepared, chosen: Fit, singles: tuple[Fit, ...], combos: dict[frozenset[str], Fit],
                 asked: list[Effect], effects: list[Effect]) -> list[Job]:
    """The fits `_swapped` will ask for where the search chooses `chosen` again: of two or more, each
    without an effect that a slow effect asked for looks like, with that slow effect in its place
    (where the fit without it is made), so that the slow swap (a q6 spring for a release delay beside
    a tilt and a mass, a batch of one after the slow singles) runs beside them."""
    lead = _effects_of(chosen, effects)
    if len(lead) < 2:
        return []
    jobs = []
    for e in lead:
        base = _made([x.label for x in lead if x is not e], singles, combos)
        if base is not None:
            jobs += [_job(prep, base, other, effects) for other in asked if other.name in e.look_alikes]
    return jobs


def _made(labels: list[str] | tuple[str, ...], singles: tuple[Fit, ...],
          combos: dict[frozenset[str], Fit]) -> Fit | None:
    """The fit of the effects `labels` made so far: a single, or a fit of two or more in `combos`."""
    if len(labels) == 1:
        return next((f for f in singles if f.effects == tuple(labels)), None)
    return combos.get(frozenset(labels))


def _fewer(prep: Prepared, f: Fit, singles: tuple[Fit, ...], effects: list[Effect],
           combos: dict[frozenset[str], Fit], fitter: Fitter) -> list[Fit]:
    """The fits of f's effects but one, each in turn: the singles and `combos` where fitted before,
    the others in one batch, started where f ended (and kept in `combos`)."""
    lead = _effects_of(f, effects)
    found: dict[frozenset[str], Fit | None] = {}
    jobs: dict[frozenset[str], Job] = {}
    for drop in lead:
        rest = tuple(e for e in lead if e is not drop)
        key = frozenset(e.label for e in rest)
        found[key] = _made([e.label for e in rest], singles, combos)
        if found[key] is None:
            jobs[key] = (Hypothesis(rest), np.array([f.values[e.label][p.name] for e in rest for p in e.params]))
    combos.update(zip(jobs, fitter.fits(list(jobs.values())), strict=True))
    return [found[k] or combos[k] for k in found]


def _without_indistinct(prep: Prepared, top: Fit, singles: tuple[Fit, ...], effects: list[Effect],
                        combos: dict[frozenset[str], Fit], fitter: Fitter) -> Fit:
    """`top`, or where some of its effects are not told apart from their absence (`distinct`) and
    two or more are, the fit of those others: an effect that the fit does without may have stood in
    for the search's way there (a tilt, the best single beside a heavier AB1 and a release impulse
    that is too small alone to be tried in pairs), not for the recording. Where fewer than two of
    three or more are told apart, the best of its fits with one effect fewer that tells each of its
    effects apart: an effect that does nothing leaves the fit's covariance singular and every interval
    infinite (MuJoCo every-pair seed 16900: AB2's mass and a time offset, with a release delay at its
    bound 0 beside them, the pair of the two never fitted)."""
    by_label = {e.label: e for e in effects}
    kept = [lbl for lbl in top.effects if distinct(prep, top, by_label[lbl], effects)]
    if len(kept) < 2 and len(top.effects) >= 3:
        told = [f for f in _fewer(prep, top, singles, effects, combos, fitter)
                if all(distinct(prep, f, by_label[lbl], effects) for lbl in f.effects)]
        return _best(told) if told else top
    if len(kept) == len(top.effects) or len(kept) < 2:
        return top
    base = _made(kept[:-1], singles, combos)
    if base is None:
        return top
    return _combined(prep, combos, [(base, by_label[kept[-1]])], effects, fitter)[0]


def _combined(prep: Prepared, combos: dict[frozenset[str], Fit], candidates: list[tuple[Fit, Effect]],
              effects: list[Effect], fitter: Fitter) -> list[Fit]:
    """The fits of the candidates (a fit, an effect more; each fit once), from `combos` where fitted
    before, the others in one batch: each started where its fit ended and at the added effect's own start."""
    jobs: dict[frozenset[str], Job] = {}
    for one, e in candidates:
        key = frozenset((*one.effects, e.label))
        if key not in combos and key not in jobs:
            jobs[key] = _job(prep, one, e, effects)
    combos.update(zip(jobs, fitter.fits(list(jobs.values())), strict=True))
    # Each fit once: a pair reached from both its effects (tilt + AB1's mass, AB1's mass + tilt) would
    # otherwise fill both of the next size's GROW_PARENTS places.
    keys = dict.fromkeys(frozenset((*one.effects, e.label)) for one, e in candidates)
    return [combos[k] for k in keys]


def _job(prep: Prepared, one: Fit, e: Effect, effects: list[Effect]) -> Job:
    """The fit of `one`'s effects and e, started where `one` ended and at e's own start."""
    lead = _effects_of(one, effects)
    n = sum(len(x.params) for x in lead)
    return Hypothesis((*lead, e)), np.concatenate([one.x[:n], starts_of(prep, Hypothesis((e,)))[0]])


def _path(chosen: Fit, singles: tuple[Fit, ...], combos: dict[frozenset[str], Fit], stopped: bool) -> list[Fit]:
    """The fits a forward search as the one that chose `chosen` grows again (`_forward`): its
    first effect's single (whose pairs it always tries), then each fit with one more of its effects
    that it went beyond, and `chosen` unless the search `stopped` there, within the noise."""
    last = max(len(chosen.effects) - (1 if stopped else 0), 1)  # the first single's pairs: always
    found = [_made(chosen.effects[:k], singles, combos) for k in range(1, last + 1)] if chosen.effects else []
    return [f for f in found if f is not None]


def _paired(nominal: Fit, singles: tuple[Fit, ...], effects: list[Effect], best: Fit) -> list[tuple[Fit, Effect]]:
    """The pairs the search tries (a single, the effect to add): the best single with each of the
    next few by BIC (its own variants take no place; theirs join them) and every effect fitted on demand, its
    variants with the same (a late release splits the momentum as a heavier AB1 would: AB2's mass
    with the delay can be the truth where AB1's mass is the best single), and the next few singles
    (the first's variants among them) that are significant alone in pairs among themselves."""
    by_label = {e.label: e for e in effects}
    first = by_label[best.label]
    # The effects fitted on demand join below, so they take no place: with their singles fitted, the
    # second search's shortlist holds the first's (a spring ranked above a tilt pushed out the tilt
    # beside a release delay: the pair the first search had chosen, not tried again).
    ranked = sorted((f for f in singles if by_label[f.label].name != first.name
                     and by_label[f.label].on_demand is None), key=lambda f: f.bic)
    shortlist = {f.label for f in ranked[:SLOW_SHORTLIST if first.on_demand is not None else PAIR_SHORTLIST]}
    # A shortlisted effect's variants too: one vehicle's mass error splits the momentum much as the
    # other's of the opposite sign does, so beside another effect the wrong one can rank above it alone.
    shortlist |= {e.label for e in effects if e.name in {by_label[x].name for x in shortlist}}
    shortlist |= {e.label for e in effects if e.on_demand is not None}  # fitted because its signature is left
    variants = [f for f in singles if by_label[f.label].name == first.name and f.label != best.label]
    candidates = [(one, e) for one in (best, *variants) for e in effects
                  if e.label in shortlist and e.name != first.name]
    others = sorted((f for f in singles if f.label != best.label), key=lambda f: f.bic)  # the first's variants too
    runners = [f for f in others[:PAIR_SHORTLIST] if significant(f, nominal) and by_label[f.label].on_demand is None]
    candidates += [(a, by_label[b.label]) for a, b in itertools.combinations(runners, 2)
                   if by_label[a.label].name != by_label[b.label].name]
    return candidates


def _grown(nominal: Fit, singles: tuple[Fit, ...], effects: list[Effect], level: list[Fit]) -> list[tuple[Fit, Effect]]:
    """The fits with one effect more than `level`'s (a fit, the effect to add): each of its
    GROW_PARENTS best (by BIC) with every effect not in it, of no name in it (one mass error), that
    lowers BIC alone (a small effect beside large ones explains little of the nominal's misfit
    alone); an effect fitted on demand (slow) with the best one only."""
    alone = {f.label for f in singles if f.bic < nominal.bic}
    out = []
    for rank, parent in enumerate(sorted(level, key=lambda f: f.bic)[:GROW_PARENTS]):
        names = {e.name for e in _effects_of(parent, effects)}
        out += [(parent, e) for e in effects
                if e.label in alone and e.name not in names and (e.on_demand is None or rank == 0)]
    return out


def quasi_gap(f: Fit, ref: Fit) -> float:
    """Fit f's BIC above `ref`'s with the chi-squares counted in units of ref's dispersion (the
    quasi-likelihood BIC, chi2 / c + k ln N, c the overdispersion of the best model): a misfit
    correlated in time, as any real engine leaves, makes chi-square differences larger than the
    evidence by that factor, while a parameter more costs ln N all the same. Only the effects'
    parameters count (`_free`): a nuisance has its prior's residual in chi2 already, and a spring's
    two ringing-state nuisances, counted as free too, cost it 2 ln N: the subtle MuJoCo spring 6700
    was named a release impulse and the tilt + spring 7600 an unexplained mismatch."""
    return (f.chi2 - ref.chi2) / max(ref.dispersion, 1.0) + (_free(f) - _free(ref)) * math.log(f.n)


def _free(f: Fit) -> int:
    """The number of a fit's effect parameters (its nuisances, held by their priors, not counted)."""
    return sum(len(v) for v in f.values.values())


def _best(fits: list[Fit] | tuple[Fit, ...]) -> Fit:
    """The fit the search takes among `fits`: the lowest quasi-likelihood BIC (`quasi_gap`), the
    dispersion the lowest-BIC fit's. Look-alikes part by their parameters then: on the MuJoCo engine
    a 42 ms release delay beside drag was named a release impulse (two parameters to the delay's
    one) on a chi2 16 lower at a dispersion of 7, 2.3 of its units: less than the ln N = 8.9 that
    the impulse's second parameter costs (seed 8501 of the large study)."""
    ref = min(fits, key=lambda f: f.bic)
    return min(fits, key=lambda f: quasi_gap(f, ref))


def _alternatives(fits: tuple[Fit, ...], chosen: Fit) -> dict[str, float]:
    """Other fits (singles, pairs, more) without all of the named effects whose quasi-likelihood
    BIC (`quasi_gap`) is within AMBIGUOUS_DBIC of the chosen fit's: they explain the recording
    about as well (e.g. a short release delay and a release impulse); the values are those gaps."""
    if not chosen.effects:
        return {}
    gaps = {f.label: quasi_gap(f, chosen) for f in fits if not set(chosen.effects) <= set(f.effects)}
    return {label: g for label, g in sorted(gaps.items(), key=lambda x: x[1]) if g < AMBIGUOUS_DBIC}


def _about_as_good(f: Fit, chosen: Fit) -> bool:
    """Whether fit f's BIC is below the chosen fit's `_bar`: within AMBIGUOUS_DBIC of it, the whole
    difference per unit of its dispersion (its parameter cost too: more generous than `quasi_gap` to
    a fit with more effects, whose spread the widened intervals take in)."""
    return f.bic < _bar(chosen)[1]


def _bar(f: Fit) -> Bar:
    """A fit's BIC, and the BIC below which another explains the recording about as well: AMBIGUOUS_DBIC
    units of its dispersion above it (`_about_as_good`; a slow fit's `_Hopeless` stop)."""
    return f.bic, f.bic + AMBIGUOUS_DBIC * max(f.dispersion, 1.0)


def _widened(chosen: Fit, fits: tuple[Fit, ...]) -> Fit:
    """The chosen fit with each interval widened to hold the intervals of the same parameters in
    the other fits that have the effect and explain the recording about as well (BIC within
    AMBIGUOUS_DBIC per unit of the misfit's dispersion): those with one more effect (how far an
    estimate moves when another is let in) and the alternatives (a drag named beside a release
    impulse, where drag beside a release delay is about as good: which partner is right is part of
    the drag's uncertainty)."""
    ci = {label: dict(v) for label, v in chosen.ci95.items()}
    for f in fits:
        if f.label == chosen.label or not _about_as_good(f, chosen):
            continue
        for label, params in ci.items():
            if label not in f.ci95:
                continue
            for name, (lo, hi) in params.items():
                a, b = f.ci95[label][name]
                if math.isfinite(a) and math.isfinite(b):
                    params[name] = (min(lo, a), max(hi, b))
    return dataclasses.replace(chosen, ci95=ci)


def _effects_of(f: Fit, effects: list[Effect]) -> tuple[Effect, ...]:
    return tuple(e for lbl in f.effects for e in effects if e.label == lbl)


def _prediction(prep: Prepared, f: Fit, effects: list[Effect]) -> dict[str, np.ndarray]:
    """The model's columns with a fit's parameters and nuisances."""
    return predicted(prep, Hypothesis(_effects_of(f, effects)), np.array(f.x))


def _tested(prep: Prepared, f: Fit, effects: list[Effect], pred: dict[str, np.ndarray] | None = None,
            mismatch: Mismatch | None = None) -> NoiseTest:
    """A fit's noise test, of its columns `pred` (`_prediction`; and their located `mismatch`) where
    they are made already; q4 judged where the fit's model predicts it from its command (a slowing
    servo), else the servo's own test, apart."""
    hyp = Hypothesis(_effects_of(f, effects))
    x = np.array(f.x)
    columns = predicted(prep, hyp, x) if pred is None else pred
    return noise_test(prep, columns, mismatch, servo=hyp.scenario(x).slowdown is not None)


def _named_text(mismatch: Mismatch, nominal: Fit, chosen: Fit, alternatives: dict[str, float]) -> str:
    """The verdict's sentence for named effects: what, by how much, and what explains it about as well."""
    also = "".join(f", though {label} instead explains it almost as well (BIC {d:+.1f}, its chi2 in units of the "
                   "misfit's dispersion)"
                   for label, d in alternatives.items())
    return (f"The recording shows {described(chosen)}: BIC lower by {nominal.bic - chosen.bic:.0f} than the "
            f"nominal model" + (f", mismatch from the {mismatch.phase} at {mismatch.t_start:.2f} s"
                                if mismatch.phase else "") + also + ".")
