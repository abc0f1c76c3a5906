#!/usr/bin/env bash
# The method comparisons of docs/results.md on the `cpu` preset, resumable (run it again to go
# on; finished runs are skipped). Two sweeps at a time, each one 1-thread run after another, so
# the 2 cores always hold two runs:
#   1. the 3-seed comparison of the imitation methods, then the pair-discriminator ablation;
#   2. the BC-augmented comparison from 1 demo: ROT against PatchAIL + annealed BC, 2 seeds.
# Results go to ${OUT:-runs/comparison}/{methods,pair,bc-augmented}; `patchail report DIR` makes
# the tables and curves. docs/results.md's tables are built from the finished runs kept in
# docs/results/comparison/: `python benchmarks/archive_runs.py runs/comparison/methods
# docs/results/comparison/methods` adds new ones, and copying the other way before a rerun makes
# the sweeps skip the runs already kept.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/comparison}
P=.venv/bin/patchail
one=(--tasks cartpole_swingup --workers 1 --set num_threads=1)
( $P sweep "${one[@]}" --methods patchail patchail-w patchail-b shared-enc indep-enc bc --seeds 1-3 \
    --out "$OUT/methods" ) &
( $P sweep "${one[@]}" --methods patchail rot --grid bc-augmented --seeds 1-2 --out "$OUT/bc-augmented"
  $P sweep "${one[@]}" --methods patchail --grid pair --seeds 1-3 --out "$OUT/pair" ) &
wait
