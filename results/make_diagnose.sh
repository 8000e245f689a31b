#!/usr/bin/env bash
# Regenerates results/diagnose/ (issue 5): synthetic recordings with concealed effects, diagnosed blind.
#
#   bash results/make_diagnose.sh     (a few minutes on 2 cores)
set -euo pipefail
cd "$(dirname "$0")/.."
python -m hopplan.diagnose.study results/diagnose --per-effect 10 --duration 10 --seed 1000
