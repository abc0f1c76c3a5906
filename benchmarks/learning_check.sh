#!/usr/bin/env bash
# The learning checks (benchmarks, not tests), one run at a time on all cores, resumable:
#   bash benchmarks/learning_check.sh rl 1 2                 # DrQ-v2 cpu preset, true reward
#   bash benchmarks/learning_check.sh patchail 1             # imitation from the bundled demos
#   bash benchmarks/learning_check.sh "patchail patchail-w patchail-b shared-enc indep-enc" 1
# Runs go to ${RUNS:-runs/learning}/<method>_seed<S>; run again to resume. Extra config with
# SET="key=value key=value", another task with TASK=freeway (default cartpole_swingup). Each run
# stops after MINUTES (default 90) minutes of training, the issue's budget, with a final
# evaluation there. Wall time and peak memory are in each run's time.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
methods=$1; shift
RUNS=${RUNS:-runs/learning}
TASK=${TASK:-cartpole_swingup}
MINUTES=${MINUTES:-90}
mkdir -p "$RUNS"
sets=()
for kv in ${SET:-}; do sets+=(--set "$kv"); done
for m in $methods; do
  for s in "$@"; do
    out="$RUNS/${m}_seed$s"
    if [ "$m" = rl ]; then cmd=(rl); else cmd=(train --method "$m"); fi
    OMP_WAIT_POLICY=PASSIVE /usr/bin/time -v -o "$out.time.txt" .venv/bin/patchail "${cmd[@]}" \
      --task "$TASK" --preset cpu --seed "$s" --out "$out" --minutes "$MINUTES" \
      --no-progress "${sets[@]}" > "$out.log" 2>&1
    tail -n 1 "$out.log"
  done
done
