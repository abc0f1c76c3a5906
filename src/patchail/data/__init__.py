"""Data: the frame-efficient replay buffer and the typed batches it returns."""

from patchail.data.batches import ImitationBatch, ReplayBatch, random_replay_batch
from patchail.data.replay import ReplayBuffer

__all__ = ["ImitationBatch", "ReplayBatch", "ReplayBuffer", "random_replay_batch"]
