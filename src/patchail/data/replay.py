"""In-memory replay that stores every rendered frame once.

A stacked observation of ``k`` frames shares ``k - 1`` frames with its neighbours, so
storing stacks (as DrQ-v2 does) costs ``k`` times the memory and a separate next
observation costs it again. Here each *step* of an episode occupies one slot holding the
newest frame ``(3, H, W)``, the action that led to it, its reward and whether it ended
the episode. Stacks and n-step returns are assembled by index at sample time:

* the stack of step ``t`` is frames ``t-k+1 .. t``, each index clamped to the episode's
  first step, which repeats the first frame exactly as :meth:`DMCEnv.reset` does;
* the n-step target of step ``t`` sums ``gamma^(j-1) r_{t+j}`` for ``j = 1..n`` while the
  steps stay in the same episode. It stops early at the end of the episode: at a terminal
  step the bootstrap discount is 0, at a time-limit truncation (or at the newest stored
  step of a running episode) it bootstraps from the last reached observation with
  ``gamma^m``, which is still a valid (shorter) Bellman target.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch


class ReplayBuffer:
    """Ring buffer of episode steps.

    Args:
        capacity: number of steps kept (one frame each); older steps are overwritten.
        frame_shape: ``(C, H, W)`` of a single frame, e.g. ``(3, 84, 84)``, or ``(S,)`` for
            state vectors (with ``frame_stack=1``).
        action_dim: size of the action vector.
        frame_stack: frames per observation ``k``.
        nstep: horizon ``n`` of the returns.
        gamma: discount.
        seed: seed of the sampling generator.
        dtype: storage dtype (uint8 pixels; float32 for state vectors).
    """

    def __init__(
        self,
        capacity: int,
        frame_shape: tuple[int, ...],
        action_dim: int,
        frame_stack: int = 3,
        nstep: int = 3,
        gamma: float = 0.99,
        seed: int = 0,
        dtype=np.uint8,
    ) -> None:
        if capacity < frame_stack + nstep + 1:
            raise ValueError(f"capacity {capacity} is too small for frame_stack and nstep")
        self.capacity = int(capacity)
        self.frame_shape = tuple(frame_shape)
        self.action_dim = int(action_dim)
        self.frame_stack = int(frame_stack)
        self.nstep = int(nstep)
        self.gamma = float(gamma)
        self.rng = np.random.default_rng(seed)
        self._frames = np.zeros((self.capacity, *self.frame_shape), dtype=dtype)
        self._frames_t = torch.from_numpy(self._frames)  # shares memory; fast parallel gather
        self._actions = np.zeros((self.capacity, self.action_dim), dtype=np.float32)
        self._rewards = np.zeros(self.capacity, dtype=np.float32)
        self._terminal = np.zeros(self.capacity, dtype=bool)
        self._ep_start = np.full(self.capacity, -1, dtype=np.int64)
        self._added = 0  # absolute index of the next step to be written
        self._current_start = -1
        self._transitions = 0  # stored (s, a, s') transitions, including overwritten ones

    # ------------------------------------------------------------------ writing
    def _write(self, frame: np.ndarray, action, reward: float, terminal: bool) -> None:
        slot = self._added % self.capacity
        frame = np.asarray(frame)
        channels = self.frame_shape[0]
        if frame.shape[1:] != self.frame_shape[1:] or frame.shape[0] % channels:
            raise ValueError(f"observation of shape {frame.shape} does not fit frames {self.frame_shape}")
        self._frames[slot] = frame[-channels:]  # newest frame of the stack
        self._actions[slot] = action
        self._rewards[slot] = reward
        self._terminal[slot] = terminal
        self._ep_start[slot] = self._current_start
        self._added += 1

    def add_first(self, obs: np.ndarray) -> None:
        """Start an episode with the observation returned by ``reset()``."""
        self._current_start = self._added
        self._write(obs, 0.0, 0.0, False)

    def add(self, action: np.ndarray, reward: float, obs: np.ndarray, terminated: bool) -> None:
        """Append the step ``(action, reward, next obs)``; ``terminated`` excludes truncation."""
        if self._current_start < 0:
            raise RuntimeError("add_first() must start an episode before add()")
        self._write(obs, action, reward, terminated)
        self._transitions += 1

    # ------------------------------------------------------------------ reading
    def __len__(self) -> int:
        """Number of sampleable transitions currently held (approximately the stored steps)."""
        return max(0, min(self._added, self.capacity) - 1)

    @property
    def num_steps(self) -> int:
        """Steps currently held in memory."""
        return min(self._added, self.capacity)

    @property
    def oldest(self) -> int:
        return max(0, self._added - self.capacity)

    def bytes_per_transition(self) -> float:
        """Memory of one stored step (frame + action + reward + flags + index)."""
        total = (self._frames.nbytes + self._actions.nbytes + self._rewards.nbytes
                 + self._terminal.nbytes + self._ep_start.nbytes)
        return total / self.capacity

    def _same_episode_next(self, idx: np.ndarray, offset: int) -> np.ndarray:
        nxt = idx + offset
        in_memory = nxt < self._added
        return in_memory & (self._ep_start[nxt % self.capacity] == self._ep_start[idx % self.capacity])

    def _valid(self, idx: np.ndarray) -> np.ndarray:
        slot = idx % self.capacity
        first_of_stack = np.maximum(idx - (self.frame_stack - 1), self._ep_start[slot])
        return (idx >= self.oldest) & (first_of_stack >= self.oldest) & self._same_episode_next(idx, 1)

    def sample_indices(self, batch_size: int) -> np.ndarray:
        """Uniformly sample absolute step indices that have a next step (rejection sampling)."""
        lo, hi = self.oldest, self._added - 1
        if hi <= lo:
            raise RuntimeError("the replay buffer holds no complete transition yet")
        idx = self.rng.integers(lo, hi, size=batch_size)
        for _ in range(100):
            bad = ~self._valid(idx)
            if not bad.any():
                return idx
            idx[bad] = self.rng.integers(lo, hi, size=int(bad.sum()))
        raise RuntimeError("could not sample valid transitions; is every episode a single step?")

    def stack_indices(self, idx: np.ndarray) -> np.ndarray:
        """``(B, k)`` absolute frame indices of the stacked observation at steps ``idx``."""
        offsets = np.arange(-(self.frame_stack - 1), 1)
        start = self._ep_start[idx % self.capacity]
        return np.maximum(idx[:, None] + offsets[None, :], start[:, None])

    def _stacks(self, idx: np.ndarray) -> torch.Tensor:
        flat = torch.from_numpy((self.stack_indices(idx) % self.capacity).reshape(-1))
        frames = self._frames_t.index_select(0, flat)
        return frames.view(len(idx), -1, *self.frame_shape[1:])

    def nstep_targets(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(reward (B,), discount (B,), last index (B,))`` of the n-step return from ``idx``."""
        reward = np.zeros(len(idx), dtype=np.float64)
        last = idx.copy()
        alive = np.ones(len(idx), dtype=bool)
        ended_terminal = np.zeros(len(idx), dtype=bool)
        for j in range(1, self.nstep + 1):
            ok = alive & self._same_episode_next(idx, j)
            slot = (idx + j) % self.capacity
            reward += np.where(ok, self.gamma ** (j - 1) * self._rewards[slot], 0.0)
            last = np.where(ok, idx + j, last)
            term = ok & self._terminal[slot]
            ended_terminal |= term
            alive = ok & ~term
        discount = np.where(ended_terminal, 0.0, self.gamma ** (last - idx))
        return reward.astype(np.float32), discount.astype(np.float32), last

    def pair_sequence(self, idx: np.ndarray, last: np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
        """The one-step pairs inside each n-step return, for rewards recomputed at update time.

        Returns ``obs_seq`` ``(B, n + 1, 3k, H, W)``: the stacks at steps ``idx + j``, ``j = 0..n``
        (indices past ``last`` repeat ``last``), and ``pair_weight`` ``(B, n)``: ``gamma^j`` where the
        pair ``(obs_seq[:, j], obs_seq[:, j + 1])`` lies inside the return (``idx + j < last``),
        else 0. Then ``sum_j pair_weight[:, j] * r_j`` is the n-step reward of per-pair rewards ``r_j``.
        """
        j = np.arange(self.nstep + 1)
        steps = np.minimum(idx[:, None] + j[None, :], last[:, None])  # (B, n+1)
        stacks = self._stacks(steps.reshape(-1))
        obs_seq = stacks.view(len(idx), self.nstep + 1, *stacks.shape[1:])
        inside = idx[:, None] + j[None, :-1] < last[:, None]
        weight = np.where(inside, self.gamma ** j[None, :-1], 0.0).astype(np.float32)
        return obs_seq, torch.from_numpy(weight)

    def gather(self, idx: np.ndarray, next_obs_1: bool = False, pairs: bool = False) -> dict[str, torch.Tensor]:
        """Assemble the batch for step indices ``idx`` (see :meth:`sample`)."""
        reward, discount, last = self.nstep_targets(idx)
        batch = {
            "obs": self._stacks(idx),
            "action": torch.from_numpy(self._actions[(idx + 1) % self.capacity]),
            "reward": torch.from_numpy(reward),
            "discount": torch.from_numpy(discount),
            "next_obs": self._stacks(last),
        }
        if next_obs_1:
            batch["next_obs_1"] = self._stacks(idx + 1)
        if pairs:
            batch["obs_seq"], batch["pair_weight"] = self.pair_sequence(idx, last)
        return batch

    def sample(self, batch_size: int, next_obs_1: bool = False, pairs: bool = False) -> dict[str, torch.Tensor]:
        """A uniform batch.

        Returns a dict of tensors: ``obs`` and ``next_obs`` ``(B, 3k, H, W)`` uint8 (``next_obs``
        is the n-step bootstrap observation), ``action`` ``(B, A)``, ``reward`` ``(B,)`` (the
        discounted n-step sum of stored rewards), ``discount`` ``(B,)`` (``gamma^m``, 0 after a
        terminal step) and, with ``next_obs_1``, the observation one agent step later
        ``(B, 3k, H, W)``, for discriminators that judge ``(s, s')`` pairs. With ``pairs``, also
        ``obs_seq`` and ``pair_weight`` of :meth:`pair_sequence`.
        """
        return self.gather(self.sample_indices(batch_size), next_obs_1=next_obs_1, pairs=pairs)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Contents and counters as tensors and plain values (safe for ``weights_only`` loading)."""
        held = self.num_steps
        return {
            "capacity": self.capacity,
            "added": self._added,
            "current_start": self._current_start,
            "transitions": self._transitions,
            "frames": torch.from_numpy(self._frames[:held]),
            "actions": torch.from_numpy(self._actions[:held]),
            "rewards": torch.from_numpy(self._rewards[:held]),
            "terminal": torch.from_numpy(self._terminal[:held]),
            "ep_start": torch.from_numpy(self._ep_start[:held]),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if int(state["capacity"]) != self.capacity:
            raise ValueError(f"replay capacity {state['capacity']} in checkpoint != {self.capacity}")
        held = state["frames"].shape[0]
        if state["frames"].shape[1:] != self._frames.shape[1:]:
            raise ValueError("replay frame shape in checkpoint does not match the configuration")
        self._frames[:held] = state["frames"].numpy()
        self._actions[:held] = state["actions"].numpy()
        self._rewards[:held] = state["rewards"].numpy()
        self._terminal[:held] = state["terminal"].numpy()
        self._ep_start[:held] = state["ep_start"].numpy()
        self._added = int(state["added"])
        self._current_start = int(state["current_start"])
        self._transitions = int(state["transitions"])
        self.rng.bit_generator.state = state["rng"]
