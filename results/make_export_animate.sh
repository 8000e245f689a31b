#!/usr/bin/env bash
# Regenerates results/export/ and results/animate/ (issue 6: URDF export, hop animation).
#
#   bash results/make_export_animate.sh     (from anywhere; about 15 s on 2 cores)
#
# export/<problem>.urdf: the chain of each problem file as a URDF (planar root left to the
#                        loader: pin.buildModelFromUrdf(FILE, pin.JointModelPlanar())).
# animate/<problem>.gif: the problem's default hop (hopplan simulate --animate), both vehicles
#                        with their arms, CoM paths, the release marked; the toss slowed down.
set -euo pipefail
cd "$(dirname "$0")/.."
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkdir -p results/export results/animate
for problem in nps_fss_s3 ames_irg_s3; do
    hopplan export "problems/$problem.toml" --urdf "results/export/$problem.urdf"
    hopplan simulate "problems/$problem.toml" --animate --out "$tmp/$problem" > /dev/null
    cp "$tmp/$problem/hop.gif" "results/animate/$problem.gif"
done
