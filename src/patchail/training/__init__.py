"""Training loops (true reward, imitation), checkpoints and run-directory logging."""

from patchail.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from patchail.training.trainer import RunDirError, Trainer

__all__ = ["CheckpointError", "ImitationError", "ImitationTrainer", "RunDirError", "Trainer", "load_checkpoint",
           "save_checkpoint"]


def __getattr__(name: str):
    # Lazy: the imitation trainer imports the demo package, which itself uses training.checkpoint.
    if name in ("ImitationTrainer", "ImitationError"):
        from patchail.training import imitation

        return getattr(imitation, name)
    raise AttributeError(f"module 'patchail.training' has no attribute {name!r}")
