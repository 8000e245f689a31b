"""What a diagnosis shows a person: a one-page terminal report and the figures.

Figures: recording vs nominal vs refit for each pose channel (and q4), and the
residuals before and after in noise units, with the window means that `diagnose.locate`
tests, the band they leave it at, and the located window shaded.
Degrees only here (labelled); the library works in SI and radians. The figures are drawn from
`Shown`, the arrays and words they show, so that the figure worker (`figures.worker`, started by
`hopplan diagnose` before its heavy imports) draws them with matplotlib loaded meanwhile, and
without the diagnosis's own modules (this module imports them only where it reads a `Diagnosis`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from hopplan.figures import hop

if TYPE_CHECKING:
    from hopplan.diagnose import Diagnosis

FIGURES = ("trajectories.png", "residuals.png")
UNITS = {"m": ("mm", 1e3), "rad": ("deg", math.degrees(1.0))}
JOINT_FROM = {"q4": "joint replayed from the measured q4", "q4_cmd": "joint from q4_cmd (see notes)",
              "q4_pose": "q4 not measured: reconstructed from the bodies' relative pose up to the release (see notes)"}


def _unit(channel: str) -> tuple[str, float]:
    return UNITS["rad" if channel.endswith("theta") or channel == "q4" else "m"]


def report(d: Diagnosis) -> str:
    """The one-page text report."""
    p, m = d.prepared, d.mismatch
    lines = [f"diagnosis of {p.recording.label} ({p.problem.name})",
             f"  toss starts {p.toss_start_s:.3f} s, release {p.release_time_s:.3f} s ({p.release_source}); "
             + JOINT_FROM[p.joint_source],
             "  noise (rest segment): " + ", ".join(
                 f"{c} {p.sigma[c] * _unit(c)[1]:.3g} {_unit(c)[0]}" for c in p.channels)]
    if m.phase is None:
        lines.append("mismatch: none outside the noise band")
    else:
        lines.append(f"mismatch: from the {m.phase} at {m.t_start:.2f} s to {m.t_end:.2f} s in "
                     f"{', '.join(m.channels)}")
        lines += [f"  {s}" for s in m.shapes]
    lines.append("candidates (delta BIC vs nominal; negative is better):")
    for f in sorted((d.nominal, *d.singles, *d.combos), key=lambda f: f.bic):
        mark = "*" if f.label == d.chosen.label and d.named else " "
        lines.append(f" {mark} {f.label:<38} {d.delta_bic(f):>14.1f}   chi2/N {f.chi2 / f.n:8.3f}")
    from hopplan.diagnose.verdict import ALPHA

    v = d.judged
    lines.append(f"noise test (reduced chi2 per channel, limit at alpha {ALPHA:g}): nominal -> "
                 f"{v.tested}" + ("" if d.named or v.tested == "nominal" else " (the search's best, not named)"))
    for t0, t1 in zip(v.nominal_test.channels, v.chosen_test.channels, strict=True):
        lines.append(f"  {t0.channel:<10} {t0.reduced:10.4g} -> {t1.reduced:10.4g}   limit {t0.limit:.4g}"
                     + ("" if t1.consistent else "   (above)")
                     + ("   (the servo's tracking: apart, not judged)" if t1.apart else ""))
    if v.where is not None:
        w = v.where
        lines.append(f"unexplained mismatch: {' and '.join(w.phases)} {w.t_start:.2f}-{w.t_end:.2f} s, "
                     + ", ".join(f"{b} {share:.0%}" for b, share in w.bodies.items()) + " of the misfit")
        lines += [f"  {c}: {w.shapes[c]}" for c in w.channels]
        lines += [f"  candidate (not named): {c.label}, delta BIC {c.delta_bic:.1f}, explains {c.explains:.1%} of "
                  f"the misfit" for c in v.candidates]
    if d.named:
        lines.append("named effects (95 % intervals):")
        for label in d.named:
            for name, v in d.chosen.values[label].items():
                lo, hi = d.chosen.ci95[label][name]
                lines.append(f"  {label}.{name} = {v:.5g} [{lo:.5g}, {hi:.5g}] {d.chosen.units[label][name]}")
    lines.append("RMS per channel, before -> after:")
    for c in p.channels:
        u, k = _unit(c)
        lines.append(f"  {c:<10} {d.rms_before[c] * k:10.4g} -> {d.rms_after[c] * k:10.4g} {u}")
    lines += [f"warning: {w}" for w in d.chosen.warnings]
    lines += [f"note: {n}" for n in p.notes]
    lines += [f"not fitted: {name} ({why})" for name, why in d.not_fitted.items()]
    lines += [f"also consistent: {name} (BIC {dbic:+.1f} against {d.chosen.label}, its chi2 in units of the "
              f"misfit's dispersion): the recording cannot "
              f"tell them apart clearly" for name, dbic in d.alternatives.items()]
    lines.append(f"verdict: {d.verdict}")
    return "\n".join(lines)


@dataclass(frozen=True)
class Shown:
    """What the figures show of a diagnosis: plain arrays and words (it travels to the figure worker)."""

    label: str  # the recording's
    headline: str  # the verdict's
    refit_label: str  # the chosen fit's
    t: np.ndarray
    channels: tuple[str, ...]
    observed: dict[str, np.ndarray]
    release_time_s: float
    window: tuple[float, float] | None  # the located mismatch [s], if any
    before: dict[str, tuple[np.ndarray, np.ndarray, float]]  # `diagnose.band` of the nominal model ...
    after: dict[str, tuple[np.ndarray, np.ndarray, float]]  # ... and of the refit


def figures(d: Diagnosis, nominal: dict[str, np.ndarray], refit: dict[str, np.ndarray], out: Path) -> list[Path]:
    """trajectories.png (recording, nominal, refit) and residuals.png (before/after, window marked),
    drawn side by side on two cores (`figures.worker.draw_split`: in the figure worker where one was started)."""
    from hopplan.diagnose import band
    from hopplan.figures.worker import draw_split

    p, m = d.prepared, d.mismatch
    shown = Shown(p.recording.label, d.judged.headline, d.chosen.label, p.t, p.channels,
                  {c: p.observed[c] for c in p.channels}, p.release_time_s,
                  None if m.phase is None else (m.t_start, m.t_end), band(p, nominal), band(p, refit))
    paths = [out / name for name in FIGURES]
    draw_split([(_trajectories, (shown, nominal, refit, paths[0]), {}), (_residuals, (shown, paths[1]), {})])
    return paths


def _trajectories(s: Shown, nominal: dict[str, np.ndarray], refit: dict[str, np.ndarray], path: Path) -> None:
    """The recording, the nominal model and the refit, per channel."""
    t, chans = s.t, s.channels
    fig = hop.new_figure(9, 2.0 * len(chans), f"Recording vs nominal vs refit: {s.label}\n{s.headline}", title_pt=10,
                         left_in=0.9, hspace=0.15)
    axes = fig.subplots(len(chans), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, chans, strict=True):
        u, k = _unit(c)
        ax.plot(t, s.observed[c] * k, ".", ms=1.5, color="0.5", label="recording")
        ax.plot(t, nominal[c] * k, "-", lw=1.0, color="tab:red", label="nominal model")
        ax.plot(t, refit[c] * k, "--", lw=1.0, color="tab:blue", label=f"refit ({s.refit_label})")
        ax.set_ylabel(f"{c} [{u}]")
        ax.axvline(s.release_time_s, color="k", lw=0.6, ls=":")
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("time t [s] (dotted: release)")
    hop.save(fig, path)


def _residuals(s: Shown, path: Path) -> None:
    """Each channel's residual before and after, in noise units, the located window marked."""
    from matplotlib import ticker

    t, chans = s.t, s.channels
    fig = hop.new_figure(9, 2.0 * len(chans), "Residuals in noise units, linear to +-3 then logarithmic\n(thin: each "
                         "sample; thick: 0.5 s mean; dashed: where the mean leaves the noise band)\n"
                         f"{s.label}; {s.headline}", title_pt=9, left_in=0.9, hspace=0.15)
    axes = fig.subplots(len(chans), 1, sharex=True, squeeze=False)[:, 0]
    for ax, c in zip(axes, chans, strict=True):
        (z0, m0, level), (z1, m1, _) = s.before[c], s.after[c]
        ax.plot(t, z0, lw=0.4, color="tab:red", alpha=0.35)
        ax.plot(t, z1, lw=0.4, color="tab:blue", alpha=0.35)
        ax.plot(t, m0, lw=1.4, color="tab:red", label="before (nominal): residual, and its 0.5 s mean")
        ax.plot(t, m1, lw=1.4, color="tab:blue", label=f"after (refit: {s.refit_label})")
        if s.window is not None:
            ax.axvspan(*s.window, color="orange", alpha=0.15, label="located mismatch")
        for sign in (1, -1):
            ax.axhline(sign * level, color="k", lw=0.6, ls="--", label="noise band of the mean" if sign > 0 else None)
        ax.set_ylabel(f"{c} [{'encoder steps' if c == 'q4' else 'noise sigma'}]")
        ax.set_yscale("symlog", linthresh=3.0)  # linear inside +-3, logarithmic beyond: a big misfit stays in view
        ax.yaxis.set_major_formatter(ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("time t [s]")
    hop.save(fig, path)
