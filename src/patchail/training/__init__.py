"""Training loops (true reward, imitation), checkpoints and run-directory logging."""

from patchail.training.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from patchail.training.imitation import ImitationError, ImitationTrainer
from patchail.training.trainer import DivergenceError, RunDirError, Trainer

__all__ = ["CheckpointError", "DivergenceError", "ImitationError", "ImitationTrainer", "RunDirError", "Trainer",
           "load_checkpoint", "save_checkpoint"]
