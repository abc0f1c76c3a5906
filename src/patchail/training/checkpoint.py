"""Checkpoint files: :mod:`patchail.rundir` owns them; the names stay importable from here."""

from patchail.rundir import CHECKPOINT_NAME, CheckpointError, load_checkpoint, save_checkpoint

__all__ = ["CHECKPOINT_NAME", "CheckpointError", "load_checkpoint", "save_checkpoint"]
