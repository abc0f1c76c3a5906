"""The on-disk cache of rendered demo frames (``$PATCHAIL_CACHE_DIR``, ``~/.cache/patchail`` by
default), shared by the DMC renderer and the Atari replayer: entries are keyed by the demo
file's digest and the rendering settings, written atomically, and made again when damaged."""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import numpy as np

from patchail.io import atomic_write_bytes


def default_cache_dir() -> Path:
    return Path(os.environ.get("PATCHAIL_CACHE_DIR", Path.home() / ".cache" / "patchail"))


def file_digest(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def frames_cache(path: Path, make) -> tuple[np.ndarray, np.ndarray]:
    """``(frames, steps)`` read from the cache file ``path``, or ``make()``'s, written there
    atomically. A damaged cache entry is made again, never trusted."""
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as npz:
                return npz["frames"], npz["steps"]
        except Exception:
            pass
    frames, steps = make()

    def write(fh) -> None:
        buf = io.BytesIO()
        np.savez(buf, frames=frames, steps=steps)
        fh.write(buf.getvalue())

    atomic_write_bytes(path, write)
    return frames, steps
