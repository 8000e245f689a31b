#!/usr/bin/env bash
# Regenerates results/simulate/ (issue 2): the paper's configurations flown through each
# problem's servo model, with trajectory.csv, summary.json and the figures.
#
#   bash results/make_simulations.sh     (from anywhere; about 20 s on 2 cores)
#
#   nps_sa90_ra60, nps_sa90_ra45, nps_sa90_ra30   NPS FSS, SA 90 deg to RA 60, 45, 30 deg
#   ames_sa-20_ra0                                Ames IRG Astrobees, SA -20 deg to RA 0 deg
#   bench_cli.txt    python bench/bench_cli.py: whole-process times of hopplan --help, simulate (against
#                    the MuJoCo peer, bench/peer_mujoco.py) and plan on this machine (about a minute more)
set -euo pipefail
cd "$(dirname "$0")/.."
out=results/simulate
for ra in 60 45 30; do
    hopplan simulate problems/nps_fss_s3.toml --start-angle 90 --release-angle "$ra" --out "$out/nps_sa90_ra$ra"
done
hopplan simulate problems/ames_irg_s3.toml --start-angle -20 --release-angle 0 --out "$out/ames_sa-20_ra0"
python bench/bench_cli.py --repeat 3 > "$out/bench_cli.txt"
