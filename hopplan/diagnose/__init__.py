"""Diagnose a recording against the nominal model (see docs/diagnosis.md).

The public API: `diagnose(recording, problem) -> Diagnosis`, the steps it is made of
(`prepare`, `fit`, `locate`, `band`), and the effect library (`hopplan.diagnose.effects`).
"""

from hopplan.diagnose.pipeline import Diagnosis, Fit, Mismatch, Prepared, band, diagnose, fit, locate, prepare

__all__ = ["Diagnosis", "Fit", "Mismatch", "Prepared", "band", "diagnose", "fit", "locate", "prepare"]
