#!/usr/bin/env bash
# The comparisons beyond cartpole on the `cpu` preset (its per-task rows: `patchail config
# --preset cpu --task T`), resumable: run it again to go on, finished runs are skipped. Each
# sweep runs two 1-thread runs at a time on the 2 cores, in this order:
#   1. walker_stand and finger_spin: patchail, shared-enc and bc, 3 seeds; DrQ-v2 on the true
#      reward (`rl`), 2 seeds, with the imitation methods' learner settings (56 px, an update
#      every 2 agent steps: the ceiling of the learner they share, and half the cost of the
#      `rl` preset's 64 px and update every step);
#   2. walker_stand and finger_spin: patchail with the paper's (s, s') discriminator input,
#      3 seeds, and the preset for 400K frames instead of 200K, 2 seeds; on finger_spin also
#      DrQ-v2 on the true reward for 400K frames, 1 seed;
#   3. freeway: patchail, 2 seeds, the preset's 400K frames, and for 1M frames; then the
#      patch rewards aggregated by `min` instead of `mean`, for the preset's 400K frames, 2 seeds;
#      then the discriminator's Adam learning rate 5e-4 (the DMC rows') instead of 1e-4,
#      400K and 700K frames, 2 seeds; and the Dueling DQN learner on the true reward (`rl`), 400K frames,
#      2 seeds: the ceiling of the learner PatchAIL uses at this budget.
# Results go to ${OUT:-runs/tasks}/<sweep>; runs kept in docs/results/comparison/<sweep> are
# copied in first. TASKS="walker_stand" limits step 1.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-runs/tasks}
TASKS=${TASKS:-walker_stand finger_spin}
P=.venv/bin/patchail
keep() { [ -d "docs/results/comparison/$1" ] && .venv/bin/python benchmarks/archive_runs.py \
  "docs/results/comparison/$1" "$OUT/$1" || true; }
two=(--workers 2 --set num_threads=1)
learner=(--set image_size=56 --set update_every_steps=2)  # the imitation methods' learner, for `rl`
for task in $TASKS; do
  keep "methods_$task"
  $P sweep "${two[@]}" --tasks "$task" --methods patchail shared-enc bc --seeds 1-3 --out "$OUT/methods_$task"
  $P sweep "${two[@]}" --tasks "$task" --methods rl "${learner[@]}" \
      --seeds 1-2 --out "$OUT/methods_$task"
done
for task in walker_stand finger_spin; do
  keep "pair_$task"
  $P sweep "${two[@]}" --tasks "$task" --methods patchail --set disc_pair=true --set disc_frames=0 \
      --seeds 1-3 --out "$OUT/pair_$task"
  keep "long_$task"
  $P sweep "${two[@]}" --tasks "$task" --methods patchail --set frames=400000 --seeds 1-2 \
      --out "$OUT/long_$task"
done
$P sweep "${two[@]}" --tasks finger_spin --methods rl "${learner[@]}" \
    --set frames=400000 --seeds 1 --out "$OUT/long_finger_spin"
keep methods_freeway
$P sweep "${two[@]}" --tasks freeway --methods patchail --seeds 1-2 --out "$OUT/methods_freeway"
$P sweep "${two[@]}" --tasks freeway --methods patchail --set frames=1000000 --seeds 1-2 --out "$OUT/methods_freeway"
keep aggregation_freeway
$P sweep "${two[@]}" --tasks freeway --methods patchail --set aggregation=min --seeds 1-2 \
    --out "$OUT/aggregation_freeway"
keep disclr_freeway
$P sweep "${two[@]}" --tasks freeway --methods patchail --set disc_lr=0.0005 --seeds 1-2 \
    --out "$OUT/disclr_freeway"
$P sweep "${two[@]}" --tasks freeway --methods patchail --set disc_lr=0.0005 --set frames=700000 \
    --seeds 1-2 --out "$OUT/disclr_freeway"
keep rl_freeway
$P sweep "${two[@]}" --tasks freeway --methods rl --seeds 1-2 --out "$OUT/rl_freeway"
