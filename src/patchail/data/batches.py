"""Typed mini-batches: what the replay hands to a learner, and what an imitation update takes.

Shapes: ``B`` samples, observations ``(B, 3k, H, W)`` uint8 (``(B, S)`` float32 for state
vectors), actions ``(B, A)``, ``n`` the n-step horizon.
"""

from __future__ import annotations

from typing import NamedTuple

import torch


class ReplayBatch(NamedTuple):
    """One replay (or expert) sample of n-step transitions.

    ``reward`` ``(B,)`` is the discounted n-step sum of stored rewards and ``discount`` ``(B,)``
    the bootstrap factor ``gamma^m`` (0 after a terminal step); ``next_obs`` is the bootstrap
    observation ``m <= n`` steps later. Optional parts: ``next_obs_1`` the observation one agent
    step later (expert ``(s, s')`` pairs), ``obs_seq`` ``(B, n + 1, 3k, H, W)`` and ``pair_weight``
    ``(B, n)``, the one-step pairs inside each return (see :meth:`ReplayBuffer.pair_sequence`).
    """

    obs: torch.Tensor
    action: torch.Tensor
    reward: torch.Tensor
    discount: torch.Tensor
    next_obs: torch.Tensor
    next_obs_1: torch.Tensor | None = None
    obs_seq: torch.Tensor | None = None
    pair_weight: torch.Tensor | None = None

    def to(self, device: torch.device | str) -> "ReplayBatch":
        """The batch on ``device`` (absent parts stay ``None``)."""
        return ReplayBatch(*(None if t is None else t.to(device, non_blocking=True) for t in self))


class ImitationBatch(NamedTuple):
    """An imitation update's input: agent transitions from replay (``None`` for offline methods
    such as BC) and expert transitions from the demonstrations."""

    agent: ReplayBatch | None
    expert: ReplayBatch


def random_replay_batch(batch_size: int, obs_shape: tuple[int, ...], action_dim: int, nstep: int = 3,
                        gamma: float = 0.99, next_obs_1: bool = False, pairs: bool = False,
                        seed: int = 0) -> ReplayBatch:
    """A batch of random content with the replay's shapes and dtypes, for tests and benchmarks.

    Pixels are uniform uint8 (states: standard normal), actions uniform in [-1, 1], rewards
    uniform in [0, 1), full n-step returns (``discount = gamma^n``, ``pair_weight = gamma^j``).
    With ``pairs``, ``obs`` and ``next_obs`` are the first and last entries of ``obs_seq``.
    """
    g = torch.Generator().manual_seed(seed)

    def observations(*lead: int) -> torch.Tensor:
        if len(obs_shape) == 1:
            return torch.randn(*lead, *obs_shape, generator=g)
        return torch.randint(0, 256, (*lead, *obs_shape), generator=g, dtype=torch.uint8)

    b = batch_size
    seq = observations(b, nstep + 1) if pairs else None
    obs, next_obs = (seq[:, 0], seq[:, nstep]) if pairs else (observations(b), observations(b))
    action = torch.rand(b, action_dim, generator=g) * 2 - 1
    reward = torch.rand(b, generator=g)
    weight = gamma ** torch.arange(nstep, dtype=torch.float32).expand(b, nstep).contiguous() if pairs else None
    return ReplayBatch(obs, action, reward, torch.full((b,), gamma ** nstep), next_obs,
                       next_obs_1=(seq[:, 1] if pairs else observations(b)) if next_obs_1 else None,
                       obs_seq=seq, pair_weight=weight)
