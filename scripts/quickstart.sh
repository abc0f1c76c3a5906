#!/usr/bin/env bash
# Set up a fresh machine and run the main job: PatchAIL on cartpole_swingup from the bundled
# 10 expert demonstrations, `cpu` preset (200K frames: about 80 minutes on 2 cores with AMX-BF16, about 2.4x
# that without; README). Extra arguments go to
# `patchail train`. Run it again to resume.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/patchail train --method patchail --task cartpole_swingup --preset cpu --out runs/quickstart "$@"
