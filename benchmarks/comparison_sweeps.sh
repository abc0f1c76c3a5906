#!/usr/bin/env bash
# The method comparisons of docs/results.md on the `cpu` preset, resumable (run it again to go
# on; finished runs are skipped). Each sweep runs two 1-thread runs at a time on the 2 cores:
#   1. the BC-augmented comparison from 1 demo: ROT, PatchAIL and shared-enc with BC, 3 seeds;
#   2. the 3-seed comparison of the imitation methods;
#   3. the pair-discriminator ablation, 3 seeds.
# Results go to ${OUT:-runs/comparison}/{bc-augmented,methods,pair}; `patchail report DIR` makes
# the tables and curves. The finished runs kept in docs/results/comparison/ are copied in first,
# so the sweeps skip them; `python benchmarks/archive_runs.py runs/comparison/SWEEP
# docs/results/comparison/SWEEP` keeps new ones (config, status and CSVs, not the checkpoints).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/comparison}
P=.venv/bin/patchail
for sweep in bc-augmented methods pair; do
  .venv/bin/python benchmarks/archive_runs.py "docs/results/comparison/$sweep" "$OUT/$sweep"
done
two=(--tasks cartpole_swingup --workers 2 --set num_threads=1)
$P sweep "${two[@]}" --methods patchail rot shared-enc --grid bc-augmented --seeds 1-3 --out "$OUT/bc-augmented"
$P sweep "${two[@]}" --methods patchail patchail-w patchail-b shared-enc indep-enc bc --seeds 1-3 \
    --out "$OUT/methods"
$P sweep "${two[@]}" --methods patchail --grid pair --seeds 1-3 --out "$OUT/pair"
