#!/usr/bin/env bash
# Install everything patchail needs on a fresh Debian/Ubuntu machine, idempotently:
#   1. the Debian packages for headless rendering (EGL through Mesa; OSMesa as fallback),
#   2. a virtual environment at .venv in the repository root,
#   3. PyTorch (the CPU build 2.13.0 by default) and the package with its test extra.
# Re-running it does nothing that is already done.
set -euo pipefail
cd "$(dirname "$0")/.."

GL_PACKAGES="libegl1 libgl1 libgl1-mesa-dri libegl-mesa0 libosmesa6"
PY=${PYTHON:-python3}

have_gl() {
  ldconfig -p 2>/dev/null | grep -q 'libEGL.so.1' && ldconfig -p 2>/dev/null | grep -q 'libOSMesa.so' \
    && ls /usr/lib/*/dri/swrast_dri.so /usr/lib/*/dri/*swrast* >/dev/null 2>&1
}

if ! have_gl; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "setup: installing Debian packages for headless rendering: $GL_PACKAGES"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $GL_PACKAGES >/dev/null
  else
    echo "setup: error: headless OpenGL libraries are missing; install them with" >&2
    echo "  sudo apt-get install $GL_PACKAGES" >&2
    exit 1
  fi
fi

if ! "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
  echo "setup: error: Python >= 3.11 is required ($PY is $("$PY" --version 2>&1))" >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$PY" -m venv .venv

stamp=.venv/.patchail-installed
want=$(cat pyproject.toml | sha256sum | cut -d' ' -f1)
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  echo "setup: installing patchail into .venv"
  .venv/bin/python -m pip install -q --upgrade pip
  # torch first: an unpinned resolve could pull a multi-GB CUDA build on a CPU machine.
  .venv/bin/python -c 'import torch' 2>/dev/null || .venv/bin/python -m pip install -q torch==2.13.0
  .venv/bin/python -m pip install -q -e ".[test]"
  echo "$want" > "$stamp"
fi
