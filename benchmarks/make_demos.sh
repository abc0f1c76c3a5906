#!/usr/bin/env bash
# Experts and their 10-episode demos, one task after another, resumable (run again to go on):
#   bash benchmarks/make_demos.sh walker_stand finger_spin
# Each task: `patchail expert` (state DDPG, stops at 95% of the paper's expert return or after
# FRAMES frames, default 2M), then `patchail demos record` into $RUNS/<task>.npz and its summary.
# Wall time and peak memory of each session of a task are appended to $RUNS/<task>.time.txt.
# Copy a good file to src/patchail/assets/demos/<task>.npz and add its row to docs/demos.md.
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${RUNS:-runs/experts}
FRAMES=${FRAMES:-2000000}
mkdir -p "$RUNS"
for task in "$@"; do
  OMP_NUM_THREADS=1 OMP_WAIT_POLICY=PASSIVE /usr/bin/time -a -v -o "$RUNS/$task.time.txt" \
    .venv/bin/patchail expert --task "$task" --out "$RUNS/$task" --frames "$FRAMES" --no-progress \
    >> "$RUNS/$task.log" 2>&1
  tail -n 2 "$RUNS/$task.log"
  if [ ! "$RUNS/$task.npz" -nt "$RUNS/$task/checkpoint.pt" ]; then  # (re)record after training
    OMP_NUM_THREADS=1 .venv/bin/patchail demos record --task "$task" --expert "$RUNS/$task" --episodes 10 \
      --out "$RUNS/$task.npz" >> "$RUNS/$task.log" 2>&1
  fi
  .venv/bin/patchail demos info "$RUNS/$task.npz"
done
