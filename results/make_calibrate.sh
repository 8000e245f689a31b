#!/usr/bin/env bash
# Regenerates results/calibrate/ (issue 11): rehearsals flown in the independent MuJoCo engine with
# concealed testbed physics (a release delay, a body mass, other servo gains, a tilt, combinations),
# calibrated with hopplan diagnose --calibrated, and the nominal, calibrated and truth plans' commands.csv
# flown in the same engine (launch misses; --to passes). Needs the validation extra (mujoco).
#
#   bash results/make_calibrate.sh     (about 6 minutes on 2 cores at load 3-4)
set -euo pipefail
cd "$(dirname "$0")/.."
python -m hopplan.engines.calibrate_study results/calibrate
