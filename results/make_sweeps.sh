#!/usr/bin/env bash
# Regenerates results/sweep/ and results/reach/ (issue 4: sweeps and the reachable set).
#
#   bash results/make_sweeps.sh          (from anywhere; about 4 minutes on 2 cores)
#
# sweep/<config>/: sweep.csv, sweep.md, launch_speed.png (paper Fig. 11) and
#                  launch_direction.png (Fig. 13) for the paper's configurations:
#   nps_sa90        NPS FSS, SA 90 deg to RA 60, 45, 30 deg, the problem's servo on its nominal command
#   nps_sa90_max    the same pairs, the fastest toss the servo limits allow
#   nps_sa90_range  SA 90 deg, RA 85 to 0 deg every 5 deg (the curve behind Fig. 11)
#   ames_sa-20      Ames IRG Astrobee, SA -20 deg to RA 0 deg (servo; and _max)
#   ames_sa-20_range SA -20 deg, RA -15 to 85 deg every 5 deg
# reach/<problem>/: reach.csv, reach.md (envelope), reach_grid.csv (every pair), reach.png (polar plot):
#   the reachable set of both problems, fastest tosses over a 5 deg grid of start and release angles.
set -euo pipefail
cd "$(dirname "$0")/.."
NPS=problems/nps_fss_s3.toml
AMES=problems/ames_irg_s3.toml
S=results/sweep
R=results/reach

hopplan sweep "$NPS" --start-angle 90 --release-angles 60,45,30 --out "$S/nps_sa90"
hopplan sweep "$NPS" --start-angle 90 --release-angles 60,45,30 --mode max --out "$S/nps_sa90_max"
hopplan sweep "$NPS" --start-angle 90 --release-range 85:0:-5 --out "$S/nps_sa90_range"
hopplan sweep "$AMES" --start-angle -20 --release-angles 0 --out "$S/ames_sa-20"
hopplan sweep "$AMES" --start-angle -20 --release-angles 0 --mode max --out "$S/ames_sa-20_max"
hopplan sweep "$AMES" --start-angle -20 --release-range -15:85:5 --out "$S/ames_sa-20_range"

hopplan reach "$NPS" --step 5 --out "$R/nps_fss_s3"
hopplan reach "$AMES" --step 5 --out "$R/ames_irg_s3"
