"""Training loop, checkpoints and run-directory logging."""

from patchail.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from patchail.training.trainer import RunDirError, Trainer

__all__ = ["CheckpointError", "RunDirError", "Trainer", "load_checkpoint", "save_checkpoint"]
