#!/usr/bin/env bash
# Regenerates results/diagnose/mujoco/ (issue 10): recordings flown in the independent MuJoCo engine with drawn
# testbed artefacts, diagnosed blind by hopplan diagnose: large effects (the diagnosis study's draws) in
# results/diagnose/mujoco/, subtle ones (each sized to a signature drawn in 5-20 x the recording's noise:
# hopplan/engines/study.py) in results/diagnose/mujoco/subtle/; single effects (3 each) and pairs (2 each): 46
# recordings a study; and held-out draws of both (results/diagnose/mujoco/heldout/ and heldout/subtle/, 34
# recordings each). Then the measurement studies, in results/diagnose/mujoco/measure/: one recording of each
# single class and each outside-library class (12), every one measured beyond the drawn ranges: at 30 Hz, at
# 200 Hz, noisy (4 mm, 0.02 rad, 5 % dropped cells) and quiet (0.1 mm, 0.0005 rad). Last, the same 12 classes
# flown with the Ames configuration's vehicles (results/diagnose/mujoco/ames/), 4 s, 20 s and 40 s long
# (results/diagnose/mujoco/4s/, 20s/, 40s/), and with a soft grasp (results/diagnose/mujoco/soft_grasp/); and every
# pair of the single effects, large and subtle (results/diagnose/mujoco/pairs/, 21 recordings each); and the 12
# classes flown with other commands (results/diagnose/mujoco/commands/: the paper's release angles 60 and 30 deg,
# and 45 deg at twice the release rate), and three of those without the measured q4 (results/diagnose/mujoco/q4cmd/).
# Needs the validation extra (mujoco).
#
#   bash results/make_mujoco_study.sh     (about 50 minutes on 2 cores alone: sizing a subtle recording adds 5-20 s of
#   flights; an hour or more on a shared machine)
set -euo pipefail
cd "$(dirname "$0")/.."
python -m hopplan.engines.study results/diagnose/mujoco --per-effect 3 --per-pair 2 --duration 10 --seed 7000
python -m hopplan.engines.study results/diagnose/mujoco/subtle --per-effect 3 --per-pair 2 --duration 10 --seed 6000 --signature 5,20
# Held-out draws: the same two studies at seeds the diagnosis was never run on while it was being changed
# (first run at 95df23b; 2 of each class).
python -m hopplan.engines.study results/diagnose/mujoco/heldout --per-effect 2 --duration 10 --seed 11000
python -m hopplan.engines.study results/diagnose/mujoco/heldout/subtle --per-effect 2 --duration 10 --seed 13000 --signature 5,20
for spec in 30hz:rate_hz:30,jitter_ms:0.5,drop:0.02,position_mm:1,angle_rad:0.005 \
            200hz:rate_hz:200,jitter_ms:0.5,drop:0.01,position_mm:1,angle_rad:0.005 \
            noisy:rate_hz:100,jitter_ms:1,drop:0.05,position_mm:4,angle_rad:0.02 \
            quiet:rate_hz:120,position_mm:0.1,angle_rad:0.0005; do
  python -m hopplan.engines.study "results/diagnose/mujoco/measure/${spec%%:*}" --per-effect 1 --per-pair 0 --duration 10 \
    --seed 9000 --measure "${spec#*:}"
done
# The paper's other configuration (Ames): one recording of each single and outside-library class, its own draws.
python -m hopplan.engines.study results/diagnose/mujoco/ames --per-effect 1 --per-pair 0 --duration 10 --seed 9000 \
  --problem problems/ames_irg_s3.toml
# Other lengths: the same 12 classes, 4 s (first run at this session's c87b3f6), 20 s and 40 s after the rest (the
# other studies' are 10 s).
for duration in 4 20 40; do
  python -m hopplan.engines.study "results/diagnose/mujoco/${duration}s" --per-effect 1 --per-pair 0 \
    --duration "$duration" --seed 9000
done
# Another engine's choice: the welds (grasp, q6 hold) at MuJoCo's default time constant, 0.02 s (a grasp that
# gives, where the other studies' weld is as stiff as the step allows): the same 12 classes.
python -m hopplan.engines.study results/diagnose/mujoco/soft_grasp --per-effect 1 --per-pair 0 --duration 10 \
  --seed 9000 --engine soft_weld=time_constant_s:0.02
# Every pair of the seven single effects (21), one recording each, large and subtle: the five pairs above are
# those a testbed is known to show; these try the search on partners it would rank low (first run at a131a93;
# the search before 1d8707b on the same draws: docs/diagnosis.md section 5).
python -m hopplan.engines.study results/diagnose/mujoco/pairs --every-pair --per-pair 1 --duration 10 --seed 15000
python -m hopplan.engines.study results/diagnose/mujoco/pairs/subtle --every-pair --per-pair 1 --duration 10 \
  --seed 16000 --signature 5,20
# Other commands (first run at this session's 0268b02 + --command): the same 12 classes flown from 90 deg to the
# paper's other NPS release angles, 60 and 30 deg (seed paper: POSEIDYN runs at RA 60, 45, 30 deg), and to 45 deg
# at twice the nominal release rate (60 deg/s); diagnosed against problems/nps_fss_s3.toml as it is.
for spec in ra60:90,60,30 ra30:90,30,30 rate60:90,45,60; do
  python -m hopplan.engines.study "results/diagnose/mujoco/commands/${spec%%:*}" --per-effect 1 --per-pair 0 \
    --duration 10 --seed 9000 --command "${spec#*:}"
done
# Without the measured joint (first run at 2026-12-25's --drop): the same 12 classes with only q4_cmd recorded, the
# joint predicted through the problem's servo model, at the nominal command, released at 60 deg and at 60 deg/s.
for spec in nominal ra60:90,60,30 rate60:90,45,60; do
  command=()
  if [[ $spec == *:* ]]; then command=(--command "${spec#*:}"); fi
  python -m hopplan.engines.study "results/diagnose/mujoco/q4cmd/${spec%%:*}" --per-effect 1 --per-pair 0 --duration 10 \
    --seed 9000 --drop q4 "${command[@]}"
done
