"""Dueling Double DQN with n-step returns, from pixels: the base learner for the Atari games.

The network is the Nature-CNN convolutions, a Linear -> LayerNorm -> Tanh trunk to
``feature_dim`` and value / advantage heads of width ``hidden_dim`` (the authors' Atari
configuration); random-shift augmentation as for DrQ-v2; the target network follows by soft
updates (``critic_tau``). It offers the learner interface of the imitation core (see
:mod:`patchail.agents.learners`), so every imitation method trains it.
"""

from __future__ import annotations

import copy
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from patchail.agents.learner import FrozenPolicy, Learner, adam
from patchail.config import Config, parse_schedule
from patchail.data.batches import ReplayBatch
from patchail.networks import mlp, orthogonal_init, random_shift, scaled_first_conv, trunk


def dueling_q(value: torch.Tensor, advantage: torch.Tensor) -> torch.Tensor:
    """``Q(s, a) = V(s) + A(s, a) - mean_a' A(s, a')`` from ``(B, 1)`` and ``(B, n)`` -> ``(B, n)``."""
    return value + advantage - advantage.mean(dim=1, keepdim=True)


def double_dqn_target(reward: torch.Tensor, discount: torch.Tensor, q_next_online: torch.Tensor,
                      q_next_target: torch.Tensor) -> torch.Tensor:
    """``r + discount * Q_target(s', argmax_a Q_online(s', a))``: the online network picks the
    action, the target network rates it (van Hasselt et al.). ``reward``, ``discount`` ``(B,)``
    (the n-step sum and ``gamma^m``, 0 after a terminal); Q-values ``(B, n)``."""
    best = q_next_online.argmax(dim=1, keepdim=True)
    return reward + discount * q_next_target.gather(1, best).squeeze(1)


class NatureEncoder(nn.Module):
    """The Nature-DQN convolutions: ``(B, C, 84, 84)`` uint8 -> ``(B, 64 * 7 * 7)`` features."""

    def __init__(self, in_channels: int, image_size: int) -> None:
        super().__init__()
        self.convs = nn.Sequential(nn.Conv2d(in_channels, 32, 8, stride=4), nn.ReLU(),
                                   nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
                                   nn.Conv2d(64, 64, 3, stride=1), nn.ReLU())
        side = ((image_size - 8) // 4 + 1 - 4) // 2 + 1 - 2
        if side < 1:
            raise ValueError(f"image_size {image_size} is too small for the Nature-CNN encoder")
        self.feature_map = (64, side, side)
        self.repr_dim = 64 * side * side
        self.apply(orthogonal_init)

    def forward_maps(self, obs: torch.Tensor) -> torch.Tensor:
        return self.convs[1:](scaled_first_conv(self.convs[0], obs))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.forward_maps(obs).flatten(1)


class DuelingHead(nn.Module):
    """Features ``(B, repr_dim)`` -> Q-values ``(B, n)`` through a trunk and value/advantage MLPs."""

    def __init__(self, repr_dim: int, n_actions: int, feature_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.trunk = trunk(repr_dim, feature_dim)
        self.value = mlp(feature_dim, hidden_dim, 1, layers=1)
        self.advantage = mlp(feature_dim, hidden_dim, n_actions, layers=1)
        self.apply(orthogonal_init)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        x = self.trunk(h)
        return dueling_q(self.value(x), self.advantage(x))


class DuelingDQNAgent(Learner):
    """The Dueling Double DQN learner.

    Args:
        obs_shape: ``(k, H, W)`` stacked grayscale frames.
        n_actions: size of the discrete action set.
        cfg: run configuration; ``std_schedule`` is the epsilon of epsilon-greedy exploration.
        with_critic: ``False`` builds no target network and optimizer (behaviour cloning).
    """

    metric_keys = ("train/critic_loss", "train/critic_q", "train/critic_target", "train/epsilon",
                   "train/batch_reward")

    def __init__(self, obs_shape: tuple[int, ...], n_actions: int, cfg: Config, with_critic: bool = True) -> None:
        self.cfg = cfg = cfg.resolved()  # device and precision "auto" decided by the hardware
        self.device = torch.device(cfg.device)
        self.n_actions = n_actions
        self.with_critic = with_critic
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed)
            self.encoder = NatureEncoder(obs_shape[0], obs_shape[1]).to(self.device)
            self.q = DuelingHead(self.encoder.repr_dim, n_actions, cfg.feature_dim, cfg.hidden_dim).to(self.device)
        if with_critic:
            self.encoder_target = copy.deepcopy(self.encoder).requires_grad_(False)
            self.q_target = copy.deepcopy(self.q).requires_grad_(False)
            self.opt = adam(self.policy_parameters(), cfg.lr)
        self.epsilon = parse_schedule(cfg.std_schedule)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed)

    @classmethod
    def make_encoder(cls, obs_shape: tuple[int, ...], cfg: Config) -> nn.Module:
        """The Nature-CNN."""
        return NatureEncoder(obs_shape[0], obs_shape[1])

    # ------------------------------------------------------------------ helpers (the learner interface)
    def augment(self, obs: torch.Tensor) -> torch.Tensor:
        return random_shift(obs, self.cfg.aug_pad, self.generator)

    def modules(self) -> dict[str, nn.Module]:
        return {"encoder": self.encoder, "q": self.q}

    def policy_parameters(self) -> list[nn.Parameter]:
        return list(self.encoder.parameters()) + list(self.q.parameters())

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """``(B, n)`` Q-values of observations ``(B, k, H, W)``."""
        with self.autocast():
            return self.q(self.encoder(obs)).float()

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """Epsilon-greedy over every action (greedy in evaluation): an action index, ``()`` int64."""
        if not eval_mode:
            draw = torch.rand((), generator=self.generator, device=self.device)
            pick = torch.randint(self.n_actions, (), generator=self.generator, device=self.device)
            if float(draw) < self.epsilon(step):
                return np.asarray(int(pick))
        x = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        return np.asarray(int(self.q_values(x).argmax(1)[0]))

    # ------------------------------------------------------------------ learning
    def update_on_rewards(self, batch: ReplayBatch, reward: torch.Tensor, step: int,
                          actor_extra: Callable[[], torch.Tensor | None] | None = None) -> dict[str, torch.Tensor]:
        """One TD step on the n-step ``reward`` ``(B,)`` given by the caller (the Double DQN target),
        plus ``actor_extra()`` (e.g. a BC term) in the same loss, then the soft target update."""
        obs, next_obs = self.augment(batch.obs), self.augment(batch.next_obs)
        action = batch.action.view(-1).long()
        with torch.no_grad(), self.autocast():
            q_next_online = self.q(self.encoder(next_obs)).float()
            q_next_target = self.q_target(self.encoder_target(next_obs)).float()
            target = double_dqn_target(reward, batch.discount, q_next_online, q_next_target)
        q = self.q_values(obs).gather(1, action[:, None]).squeeze(1)
        loss = F.smooth_l1_loss(q, target)
        extra = actor_extra() if actor_extra else None
        if extra is not None and extra.scales_q:
            raise ValueError("the Dueling DQN learner has no actor loss to scale: its extra terms need q_weight 1")
        self.opt.zero_grad(set_to_none=True)
        (loss if extra is None else loss + extra.loss).backward()
        self.opt.step()
        self.soft_update_target()
        return {"train/critic_loss": loss.detach(), "train/critic_q": q.detach().mean(),
                "train/critic_target": target.mean(), "train/epsilon": torch.tensor(self.epsilon(step))}

    @torch.no_grad()
    def soft_update_target(self) -> None:
        tau = self.cfg.critic_tau
        for net, target in ((self.encoder, self.encoder_target), (self.q, self.q_target)):
            for p, tp in zip(net.parameters(), target.parameters()):
                tp.lerp_(p, tau)

    def bc_loss(self, obs: torch.Tensor, action: torch.Tensor, train_encoder: bool) -> torch.Tensor:
        """Behaviour cloning: cross-entropy of the Q-values, as logits, against the expert's action
        indices ``(B, 1)`` on augmented ``obs``; ``train_encoder=False`` detaches the features."""
        with torch.set_grad_enabled(train_encoder and torch.is_grad_enabled()), self.autocast():
            h = self.encoder(self.augment(obs))
        with self.autocast():
            logits = self.q(h).float()
        return F.cross_entropy(logits, action.view(-1).long())

    def policy_snapshot(self) -> nn.Module:
        """A frozen copy of the greedy policy: observations ``(B, k, H, W)`` -> action indices ``(B, 1)``."""
        net = nn.Sequential(copy.deepcopy(self.encoder), copy.deepcopy(self.q))
        return FrozenPolicy(net, self.autocast, greedy=True)

    def embedding_modules(self) -> tuple[nn.Module, nn.Module]:
        """``(encoder, Q head trunk)``: what ROT copies to embed observations for its OT cost."""
        return self.encoder, self.q.trunk

    @torch.no_grad()
    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """Target-network trunk features ``(B, feature_dim)`` for trajectory matching."""
        with self.autocast():
            return self.q_target.trunk(self.encoder_target(obs)).float()

    def q_filter(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """ROT's soft Q-filter: the fraction of samples where ``Q(s, a_E)`` beats the greedy action's
        value, which a greedy policy never lets happen, so it is ``Q(s, a_E) >= max_a Q(s, a)``."""
        with torch.no_grad():
            q = self.q_values(obs)
        return (q.gather(1, action.view(-1, 1).long()).squeeze(1) >= q.max(1).values).float().mean()

    # ------------------------------------------------------------------ persistence
    def persistent_parts(self) -> dict:
        parts = dict(self.modules())
        if self.with_critic:
            parts.update(encoder_target=self.encoder_target, q_target=self.q_target, opt=self.opt)
        return parts
