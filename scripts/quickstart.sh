#!/usr/bin/env bash
# Set up a fresh machine and run the main job.
# Until the imitation methods land, the main job is DrQ-v2 on cartpole_swingup with the true
# reward, `cpu` preset (about an hour on 2 CPU cores). Extra arguments go to `patchail rl`.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/patchail rl --task cartpole_swingup --preset cpu --out runs/quickstart "$@"
