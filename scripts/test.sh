#!/usr/bin/env bash
# Install if needed, then run the full test suite on every core (one worker per core, each test
# file on one worker, so a file's fixtures are built once). Extra arguments go to pytest
# (`-n 0` runs in this process, e.g. for a debugger).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/python -m pytest -n auto --dist loadfile "$@"
