"""Data: the frame-efficient replay buffer (demonstrations arrive in a later module)."""

from patchail.data.replay import ReplayBuffer

__all__ = ["ReplayBuffer"]
