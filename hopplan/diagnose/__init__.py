"""Diagnose a recording against the nominal model (see docs/diagnosis.md).

`diagnose(recording, model) -> Diagnosis` runs the whole pipeline: `prepare` (the recording
into what the fits need), `fit` (least squares of a `Hypothesis`, a set of effects),
`locate` (where a prediction leaves the noise band) and the search (`search.py`: every effect
alone, a stepwise forward search for more together, the verdict). The effects are `effects.LIBRARY`; a library
of one's own can be passed to `diagnose`.
"""

from hopplan.diagnose.effects import LIBRARY, Effect, Param, Scenario
from hopplan.diagnose.fit import Fit, Hypothesis, fit, predict
from hopplan.diagnose.locate import Mismatch, band, locate
from hopplan.diagnose.prepare import Prepared, prepare
from hopplan.diagnose.search import Diagnosis, diagnose

__all__ = ["LIBRARY", "Diagnosis", "Effect", "Fit", "Hypothesis", "Mismatch", "Param", "Prepared", "Scenario",
           "band", "diagnose", "fit", "locate", "predict", "prepare"]
