#!/usr/bin/env bash
# The equal-input comparison of docs/results.md (section 8) and the visual-shift experiment
# (docs/visual-shifts.md), on the `cpu` preset in fp32, resumable: run it again to go on; the
# finished runs kept in docs/results/comparison/ are copied in first, so the sweeps skip them.
# Two 1-thread runs at a time on 2 cores; about 35-45 minutes per cartpole run on one core.
#   STAGE=cartpole  the cells of the cartpole_swingup table that §2's runs do not hold, and the
#                   patches on the pose again (same_cpu), so that patches and their mean are
#                   compared on one CPU: a run's trajectory depends on the CPU it ran on;
#   STAGE=walker    walker_stand at 400K frames: patches, their mean, shared-enc on (s, s');
#   STAGE=shift     cartpole_swingup with the agent in background-medium, then color-medium:
#                   PatchAIL, its mean, indep-enc on the pose, BC.
# `python benchmarks/archive_runs.py runs/comparison/DIR docs/results/comparison/DIR` keeps the
# finished runs (config, status and CSVs).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/comparison}
STAGE=${STAGE:-cartpole}
P=.venv/bin/patchail
fp32=(--workers 2 --set num_threads=1 --precision fp32 --seeds 1-3)
pose=(--set disc_frames=1 --set disc_pair=false)
keep() { [ -d "docs/results/comparison/$1" ] && .venv/bin/python benchmarks/archive_runs.py "docs/results/comparison/$1" "$OUT/$1"; true; }
case $STAGE in
  cartpole)
    keep equal_input
    keep same_cpu
    $P sweep --tasks cartpole_swingup "${fp32[@]}" --methods patchail --out "$OUT/same_cpu"       # patches x pose
    c=(--tasks cartpole_swingup "${fp32[@]}" --out "$OUT/equal_input")
    $P sweep "${c[@]}" --methods patchail --set disc_output=mean                                  # mean x pose
    $P sweep "${c[@]}" --methods patchail --set disc_output=mean --set disc_frames=0 --set disc_pair=true  # mean x (s, s')
    $P sweep "${c[@]}" --methods indep-enc "${pose[@]}"                                           # indep-enc x pose
    $P sweep "${c[@]}" --methods shared-enc --set disc_pair=false                                 # shared-enc x s'
    ;;
  walker)
    keep equal_input_walker_stand
    w=(--tasks walker_stand --frames 400000 "${fp32[@]}" --out "$OUT/equal_input_walker_stand")
    $P sweep "${w[@]}" --methods patchail shared-enc
    $P sweep "${w[@]}" --methods patchail --set disc_output=mean
    ;;
  shift)
    for shift in background-medium color-medium; do
      keep "shift_$shift"
      s=(--tasks cartpole_swingup "${fp32[@]}" --set visual_shift=$shift --out "$OUT/shift_$shift")
      $P sweep "${s[@]}" --methods patchail bc
      $P sweep "${s[@]}" --methods patchail --set disc_output=mean
      $P sweep "${s[@]}" --methods indep-enc "${pose[@]}"
    done
    ;;
  *) echo "equal_input_sweeps.sh: STAGE must be cartpole, walker or shift, got '$STAGE'" >&2; exit 2 ;;
esac
