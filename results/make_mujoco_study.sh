#!/usr/bin/env bash
# Regenerates results/diagnose/mujoco/ (issue 10): recordings flown in the independent MuJoCo engine with drawn
# testbed artefacts, diagnosed blind by hopplan diagnose: large effects (the diagnosis study's draws) in
# results/diagnose/mujoco/, subtle ones (each sized to a signature drawn in 5-20 x the recording's noise:
# hopplan/engines/study.py) in results/diagnose/mujoco/subtle/; single effects (3 each) and pairs (2 each): 46
# recordings a study. Needs the validation extra (mujoco).
#
#   bash results/make_mujoco_study.sh     (about 30 minutes on 2 cores alone: sizing a subtle recording adds 5-20 s of
#   flights; an hour or more on a shared machine)
set -euo pipefail
cd "$(dirname "$0")/.."
python -m hopplan.engines.study results/diagnose/mujoco --per-effect 3 --per-pair 2 --duration 10 --seed 7000
python -m hopplan.engines.study results/diagnose/mujoco/subtle --per-effect 3 --per-pair 2 --duration 10 --seed 6000 --signature 5,20
