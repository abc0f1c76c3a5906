"""Atomic checkpoints that load without executing code from the file.

A checkpoint is one ``torch.save`` file of tensors and plain Python values, written through
:func:`patchail.io.atomic_write_bytes`, so a crash at any moment leaves either the old or the
new checkpoint, never a torn one. Loading uses ``torch.load(weights_only=True)``, which
refuses arbitrary pickled objects.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from patchail.errors import PatchailError
from patchail.io import atomic_write_bytes

CHECKPOINT_NAME = "checkpoint.pt"


class CheckpointError(PatchailError, RuntimeError):
    """A checkpoint file is missing, truncated or not ours."""


def save_checkpoint(path: Path, state: dict[str, Any]) -> None:
    atomic_write_bytes(path, lambda fh: torch.save(state, fh))


def load_checkpoint(path: Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no checkpoint file")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # truncated, foreign, or contains code
        # torch's own message runs over several lines of advice; its first sentence says what went wrong
        first = next((line.strip() for line in str(exc).splitlines() if line.strip()), "").split(". ")[0]
        raise CheckpointError(f"{path}: not a loadable checkpoint ({type(exc).__name__}: {first})") from None
