#!/usr/bin/env bash
# Regenerates results/plan/ (issue 3: the planner; issue 14: robust plans).
#
#   bash results/make_plans.sh          (from anywhere; about 2 minutes on 2 cores)
#
# plan/<case>/: plan.json, commands.csv, trajectory.csv, summary.json, ghost.png, momentum.png,
#               joint.png (planned = commanded, and simulated q4) and, for the first, hop.gif:
#   nps_sa90_paper   NPS FSS from SA 90 deg toward the paper's nominal launch (-127.5 deg, 0.035 m/s)
#   nps_sa90_67deg   NPS FSS from SA 90 deg toward 67 deg at 0.03 m/s
#   nps_free_30deg   NPS FSS, start angle chosen by the planner, toward 30 deg at 0.05 m/s
#   ames_sa-20       Ames IRG Astrobee from SA -20 deg toward -23 deg at 0.03 m/s
#   ames_free_127deg Ames IRG, start angle chosen, toward 127 deg at 0.02 m/s
#   nps_free_-60deg  NPS FSS, start angle chosen, toward -60 deg at 0.05 m/s (issue 14's table)
#   nps_free_110deg  NPS FSS, start angle chosen, toward 110 deg at 0.04 m/s: a slow release whose
#                    softest family member had not settled after 3 time constants (it was exit 4);
#                    the verification lengthened its cruise (plan.json robustness.settle_time_s)
# plan/family.png: the nps_sa90_paper plan flown by every servo of the family (ideal; position
#               loop at 0.4x, 1x, 2.5x gains): q4 rates and AB1 launch velocities on the target.
# plan/mujoco_reflight.md: every plan's commands.csv flown in the independent MuJoCo engine by PD
#               trackers at 10x, 2x, 0.5x and 1x the problem's gains (python -m hopplan.engines.reflight;
#               needs the validation extra): each one's AB1 launch miss of the plan's target.
# plan/unreachable.txt: what `hopplan plan` says for targets out of reach (exit code 3). It has no
#               exit-4 (no robust plan) case: at the time of writing, on a grid of 52 directions (every
#               7 deg) x 3 speeds (0.004, 0.01, 0.025 m/s), NPS from SA 90, -100 and free, Ames from SA -20,
#               60 and free, all 455 reachable targets had a robust plan.
# plan/bench.txt: python bench/bench_plan.py on this machine.
set -euo pipefail
cd "$(dirname "$0")/.."
NPS=problems/nps_fss_s3.toml
AMES=problems/ames_irg_s3.toml
P=results/plan

hopplan plan "$NPS" --direction -127.5 --speed 0.035 --start-angle 90 --out "$P/nps_sa90_paper" --animate
hopplan plan "$NPS" --direction 67 --speed 0.03 --start-angle 90 --out "$P/nps_sa90_67deg"
hopplan plan "$NPS" --direction 30 --speed 0.05 --out "$P/nps_free_30deg"
hopplan plan "$AMES" --direction -23 --speed 0.03 --start-angle -20 --out "$P/ames_sa-20"
hopplan plan "$AMES" --direction 127 --speed 0.02 --out "$P/ames_free_127deg"
hopplan plan "$NPS" --direction -60 --speed 0.05 --out "$P/nps_free_-60deg"
hopplan plan "$NPS" --direction 110 --speed 0.04 --out "$P/nps_free_110deg"
python -m hopplan.figures.plan "$NPS" -127.5 0.035 90 "$P/family.png"
python -m hopplan.engines.reflight "$P/mujoco_reflight.md" "$NPS:$P/nps_sa90_paper" "$NPS:$P/nps_sa90_67deg" \
  "$NPS:$P/nps_free_30deg" "$NPS:$P/nps_free_-60deg" "$NPS:$P/nps_free_110deg" "$AMES:$P/ames_sa-20" \
  "$AMES:$P/ames_free_127deg"

{
  for args in "$NPS --direction -100 --speed 0.04 --start-angle 90" \
              "$NPS --direction 157 --speed 0.05 --start-angle 90" \
              "$AMES --direction 157 --speed 0.5" \
              "$NPS --direction -110 --speed 0.04"; do
    echo "\$ hopplan plan $args"
    # shellcheck disable=SC2086
    hopplan plan $args --out "$P/unreachable_tmp" 2>&1 && code=0 || code=$?
    echo "exit code $code"
    echo
  done
} > "$P/unreachable.txt"
rm -rf "$P/unreachable_tmp"
python bench/bench_plan.py > "$P/bench.txt"
