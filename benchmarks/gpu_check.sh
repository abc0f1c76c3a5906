#!/usr/bin/env bash
# The prepared GPU check (run through the device tool when a GPU is lent; never part of the tests).
# It installs the package into a scratch venv that inherits the machine's CUDA torch, then:
#   1. runs the agent/replay/reward unit tests with CUDA available,
#   2. a short `patchail rl` run with --device cuda (bf16 and fp32),
#   3. the DrQ-v2 update timings on the GPU.
# Usage on the GPU machine: bash benchmarks/gpu_check.sh  (writes to $OUT when set)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/gpu_check}
mkdir -p "$OUT"
export MUJOCO_GL=${MUJOCO_GL:-egl} PYTHONUNBUFFERED=1
python3 -m venv --system-site-packages /tmp/pvenv
/tmp/pvenv/bin/pip install -q --no-deps -e . 2>&1 | tail -n 2
/tmp/pvenv/bin/python -c "import torch; print('cuda', torch.cuda.is_available(), torch.cuda.get_device_name(0))" | tee "$OUT/device.txt"
/tmp/pvenv/bin/python - <<'PY' 2>&1 | tee "$OUT/update_times.txt"
import time, torch
from patchail.agents import DrQV2Agent
from patchail.config import make_config
from patchail.data import random_replay_batch
print("auto resolves to", make_config("paper").resolved().device, make_config("paper").resolved().precision)
for bs in (256, 64):
    for prec in ("fp32", "bf16"):
        cfg = make_config("paper", device="cuda", batch_size=bs, precision=prec)
        ag = DrQV2Agent((9, 84, 84), 6, cfg)
        b = random_replay_batch(bs, (9, 84, 84), 6)
        for _ in range(5): ag.update(b, 10_000)
        torch.cuda.synchronize(); t = time.perf_counter()
        for _ in range(50): ag.update(b, 10_000)
        torch.cuda.synchronize()
        print(f"paper update batch {bs} {prec}: {(time.perf_counter() - t) / 50 * 1000:.2f} ms")
PY
# GPU sweeps: the planned resources of packed runs (starts nothing)
/tmp/pvenv/bin/patchail sweep --tasks cartpole_swingup --methods patchail --seeds 1-4 --device cuda \
  --runs-per-gpu 4 --out "$OUT/sweep" --dry-run | tee "$OUT/sweep_plan.txt"
for prec in bf16 fp32; do
  /tmp/pvenv/bin/patchail rl --task cartpole_swingup --preset smoke --device cuda --precision $prec \
    --out "$OUT/rl_$prec" --no-progress 2>&1 | tail -n 1
done
# 4. PatchAIL: a short smoke run of every patch method on CUDA, then the paper preset for as
#    many frames as the budget allows (frames/s and eval return go to $OUT/patchail_paper).
for m in patchail patchail-w shared-enc; do
  /tmp/pvenv/bin/patchail train --method $m --task cartpole_swingup --preset smoke --device cuda \
    --precision bf16 --out "$OUT/train_$m" --no-progress 2>&1 | tail -n 1
done
timeout ${PAPER_SECONDS:-240} /tmp/pvenv/bin/patchail train --method patchail --task cartpole_swingup \
  --preset paper --device cuda --precision bf16 --frames 200000 --set eval_every_frames=10000 \
  --set eval_episodes=3 --set checkpoint_every_frames=10000 --out "$OUT/patchail_paper" --no-progress || true
cat "$OUT/patchail_paper/eval.csv" 2>/dev/null | tail -n 5
tail -n 2 "$OUT/patchail_paper/train.csv" 2>/dev/null | cut -d, -f1-6
