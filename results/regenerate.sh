#!/usr/bin/env bash
# Regenerates everything in results/ from hopplan's own commands (never edit these files by hand).
#
#   bash results/regenerate.sh        (about an hour on 2 cores: the MuJoCo studies, 50 minutes, are most of it)
#
# Each part can also be made on its own with the script named below.
set -euo pipefail
cd "$(dirname "$0")/.."
bash results/make_simulations.sh     # simulate/: the paper's configurations flown through the servo model
bash results/make_plans.sh           # plan/: planned, commanded and verified hops; unreachable targets
bash results/make_sweeps.sh          # sweep/, reach/: release angle vs launch tables, the reachable sets
bash results/make_export_animate.sh  # export/, animate/: URDFs of both chains, animated hops
bash results/make_diagnose.sh        # diagnose/: blind study of the diagnosis (confusion matrix, parameter errors)
bash results/make_mujoco_study.sh    # diagnose/mujoco/: the diagnosis on recordings from the independent MuJoCo engine
bash results/make_calibrate.sh       # calibrate/: rehearse, calibrate, replan on the MuJoCo engine (issue 11)
