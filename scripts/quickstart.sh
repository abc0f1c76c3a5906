#!/usr/bin/env bash
# Set up a fresh machine and run the main job: PatchAIL on cartpole_swingup from the bundled
# 10 expert demonstrations, `cpu` preset, 200K frames (the README says how long it takes, with and
# without AMX-BF16). Extra arguments go to `patchail train`. Run it again to resume.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/patchail train --method patchail --task cartpole_swingup --preset cpu --out runs/quickstart "$@"
