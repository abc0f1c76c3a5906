"""DrQ-v2: DDPG with n-step returns, a twin critic and random-shift augmentation, from pixels.

Read top to bottom: :meth:`DrQV2Agent.act` picks actions, :meth:`DrQV2Agent.update` does one
critic step (which alone trains the encoder) and one actor step on features the actor cannot
backpropagate into, then soft-updates the target critic. Update methods return metric dicts
of detached tensors (no host sync in the hot path); the trainer converts them when logging.

It is a *base learner* of the imitation core (:mod:`patchail.agents.imitation`): an imitation
method calls :meth:`DrQV2Agent.update_on_rewards` with its own rewards and
:meth:`DrQV2Agent.bc_loss` for behaviour cloning.
"""

from __future__ import annotations

import copy
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F

from patchail.agents.learner import ActorTerm, FrozenPolicy, Learner, adam
from patchail.config import Config, parse_schedule, parse_strides
from patchail.data.batches import ReplayBatch
from patchail.networks import Actor, Critic, Encoder, IdentityEncoder, random_shift


def sample_clipped(mean: torch.Tensor, std: float, clip: float, generator: torch.Generator) -> torch.Tensor:
    """``mean + clip(std * eps, -clip, clip)``, clamped to [-1, 1] with a straight-through gradient.

    The noise carries no gradient, so gradients reach ``mean`` unchanged (reparameterised).
    """
    eps = torch.randn(mean.shape, device=mean.device, generator=generator, dtype=torch.float32)
    noise = (eps * std).clamp(-clip, clip)
    x = mean.float() + noise
    return x - x.detach() + x.detach().clamp(-1.0, 1.0)


class DrQV2Agent(Learner):
    """The DrQ-v2 learner.

    ``metric_keys`` lists the keys of the dict returned by :meth:`update`.

    Args:
        obs_shape: ``(3 * frame_stack, H, W)`` pixels, or ``(S,)`` states (then the encoder is
            the identity and there is no augmentation: DDPG on states, for experts).
        action_dim: action size ``A``.
        cfg: run configuration (learner fields are used).
        with_critic: ``False`` builds the policy alone (encoder and actor), for behaviour
            cloning, which never uses a critic.
    """

    metric_keys = ("train/critic_loss", "train/critic_q", "train/critic_target", "train/actor_loss",
                   "train/actor_std", "train/actor_saturation", "train/batch_reward")

    def __init__(self, obs_shape: tuple[int, ...], action_dim: int, cfg: Config, with_critic: bool = True) -> None:
        self.cfg = cfg = cfg.resolved()  # device and precision "auto" decided by the hardware
        self.device = torch.device(cfg.device)
        self.action_dim = action_dim
        self.with_critic = with_critic
        with torch.random.fork_rng(devices=[]):  # seeded initial weights, global RNG untouched
            torch.manual_seed(cfg.seed)
            if len(obs_shape) == 1:
                self.encoder = IdentityEncoder(obs_shape[0]).to(self.device)
            else:
                self.encoder = Encoder(obs_shape[0], obs_shape[1], cfg.encoder_channels,
                                       parse_strides(cfg.encoder_strides)).to(self.device)
            repr_dim = self.encoder.repr_dim
            self.actor = Actor(repr_dim, action_dim, cfg.feature_dim, cfg.hidden_dim).to(self.device)
            if with_critic:
                self.critic = Critic(repr_dim, action_dim, cfg.feature_dim, cfg.hidden_dim).to(self.device)
        if with_critic:
            self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
            # One Adam over encoder + critic equals separate ones: Adam is per-parameter.
            self.critic_opt = adam(list(self.encoder.parameters()) + list(self.critic.parameters()), cfg.lr)
            self.actor_opt = adam(self.actor.parameters(), cfg.lr)
        self.std = parse_schedule(cfg.std_schedule)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(cfg.seed)

    @classmethod
    def make_encoder(cls, obs_shape: tuple[int, ...], cfg: Config) -> torch.nn.Module:
        """The DrQ-v2 pixel encoder with ``encoder_strides``."""
        return Encoder(obs_shape[0], obs_shape[1], cfg.encoder_channels, parse_strides(cfg.encoder_strides))

    # ------------------------------------------------------------------ helpers
    def augment(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 4:
            return obs
        return random_shift(obs, self.cfg.aug_pad, self.generator)

    def modules(self) -> dict[str, torch.nn.Module]:
        """The trained networks by name (what a divergence check inspects)."""
        nets = {"encoder": self.encoder, "actor": self.actor}
        if self.with_critic:
            nets["critic"] = self.critic
        return nets

    def policy_parameters(self) -> list[torch.nn.Parameter]:
        """Encoder and actor parameters: what behaviour cloning trains."""
        return list(self.encoder.parameters()) + list(self.actor.parameters())

    # ------------------------------------------------------------------ acting
    @torch.no_grad()
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """Action ``(A,)`` in [-1, 1] for one observation ``(3k, H, W)`` uint8."""
        x = torch.as_tensor(obs, device=self.device).unsqueeze(0)
        with self.autocast():
            mean = self.actor(self.encoder(x)).float()
        if eval_mode:
            action = mean
        else:
            eps = torch.randn(mean.shape, device=self.device, generator=self.generator)
            action = (mean + eps * self.std(step)).clamp(-1.0, 1.0)
        return action[0].cpu().numpy()

    # ------------------------------------------------------------------ learning
    def critic_loss(self, h: torch.Tensor, action, reward, discount, h_next, step: int):
        """TD loss of both Q heads against ``r + discount * min(Q1', Q2')(s', a' ~ pi)``.

        Shapes: ``h``, ``h_next`` ``(B, repr_dim)``; ``action`` ``(B, A)``; ``reward``, ``discount`` ``(B,)``.
        """
        with torch.no_grad():
            with self.autocast():
                next_mean = self.actor(h_next)
            next_action = sample_clipped(next_mean, self.std(step), self.cfg.std_clip, self.generator)
            with self.autocast():
                tq1, tq2 = self.critic_target(h_next, next_action)
            target = reward + discount * torch.min(tq1, tq2).float()
        with self.autocast():
            q1, q2 = self.critic(h, action)
        loss = F.mse_loss(q1.float(), target) + F.mse_loss(q2.float(), target)
        return loss, q1.detach().float().mean(), target.mean()

    def update_critic(self, obs, action, reward, discount, next_obs, step: int) -> tuple[dict, torch.Tensor]:
        """One critic + encoder step. Returns metrics and the detached features of ``obs``."""
        with self.autocast():
            h = self.encoder(obs)
            with torch.no_grad():
                h_next = self.encoder(next_obs)
        loss, q, target = self.critic_loss(h, action, reward, discount, h_next, step)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        metrics = {"train/critic_loss": loss.detach(), "train/critic_q": q, "train/critic_target": target}
        return metrics, h.detach()

    def update_actor(self, h: torch.Tensor, step: int, extra: ActorTerm | None = None) -> dict:
        """One actor step maximising ``min(Q1, Q2)`` on detached features ``h`` ``(B, repr_dim)``.

        ``extra`` (e.g. a BC term) adds its loss and scales the Q term by its ``q_weight``.
        """
        with self.autocast():
            pre = self.actor.pre_tanh(h)
            mean = torch.tanh(pre)
        action = sample_clipped(mean, self.std(step), self.cfg.std_clip, self.generator)
        with self.autocast():
            q1, q2 = self.critic(h, action)
        q = torch.min(q1, q2).float().mean()
        loss = -extra.q_weight * q if extra is not None and extra.scales_q else -q
        if self.cfg.actor_preact_penalty > 0:
            # a saturated tanh gets no gradient from Q; this pulls its input back (deviation, docs/presets.md)
            loss = loss + self.cfg.actor_preact_penalty * pre.float().pow(2).mean()
        if extra is not None:
            loss = loss + extra.loss
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        # fraction of saturated mean actions: a tanh stuck at +-1 passes no gradient (DDPG's failure mode)
        saturation = (mean.detach().abs() > 0.99).float().mean()
        return {"train/actor_loss": loss.detach(), "train/actor_std": torch.tensor(self.std(step)),
                "train/actor_saturation": saturation}

    @torch.no_grad()
    def soft_update_target(self) -> None:
        tau = self.cfg.critic_tau
        for p, tp in zip(self.critic.parameters(), self.critic_target.parameters()):
            tp.lerp_(p, tau)

    def update_on_rewards(self, batch: ReplayBatch, reward: torch.Tensor, step: int,
                          actor_extra: Callable[[], ActorTerm | None] | None = None) -> dict[str, torch.Tensor]:
        """One learner step on ``batch`` (on this agent's device) with the n-step ``reward`` ``(B,)``
        given by the caller: critic and encoder, then actor, then the target critic.

        ``actor_extra()`` is called between the critic and the actor step; an :class:`ActorTerm`
        it returns (e.g. an annealed BC term) enters the actor loss.
        """
        obs = self.augment(batch.obs)
        next_obs = self.augment(batch.next_obs)
        metrics, h = self.update_critic(obs, batch.action, reward, batch.discount, next_obs, step)
        metrics.update(self.update_actor(h, step, extra=actor_extra() if actor_extra else None))
        self.soft_update_target()
        return metrics

    def bc_loss(self, obs: torch.Tensor, action: torch.Tensor, train_encoder: bool) -> torch.Tensor:
        """Behaviour cloning: mean squared error between the actor's mean action on augmented
        ``obs`` ``(B, 3k, H, W)`` and the expert's ``action`` ``(B, A)``. With ``train_encoder=False``
        the features are detached (in DrQ-v2 only the critic trains the encoder)."""
        with torch.set_grad_enabled(train_encoder and torch.is_grad_enabled()), self.autocast():
            h = self.encoder(self.augment(obs))
        with self.autocast():
            return F.mse_loss(self.actor(h).float(), action.float())

    def bc_mean(self, obs: torch.Tensor) -> torch.Tensor:
        """The actor's mean action ``(B, A)`` on augmented ``obs``, features detached (the
        Gaussian policy's mean of a mixed-logprob BC term)."""
        with torch.no_grad(), self.autocast():
            h = self.encoder(self.augment(obs))
        with self.autocast():
            return self.actor(h).float()

    def policy_snapshot(self) -> torch.nn.Module:
        """A frozen copy of the policy: uint8 observations ``(B, 3k, H, W)`` -> mean actions ``(B, A)``
        (ROT's pretrained policy for its Q-filter)."""
        return FrozenPolicy(torch.nn.Sequential(copy.deepcopy(self.encoder), copy.deepcopy(self.actor)), self.autocast)

    def embedding_modules(self) -> tuple[torch.nn.Module, torch.nn.Module]:
        """``(encoder, actor trunk)``: what ROT copies to embed observations for its OT cost."""
        return self.encoder, self.actor.trunk

    @torch.no_grad()
    def q_filter(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """The soft Q-filter of ROT: the fraction of samples ``(B, 3k, H, W)`` where the critic
        rates ``action`` ``(B, A)`` (a frozen policy's, or the expert's) above the policy's mean
        action, ``Q(s, a) > Q(s, pi(s))`` (each Q the minimum of the twin heads)."""
        with self.autocast():
            h = self.encoder(obs)
            q_expert = torch.min(*self.critic(h, action))
            q_policy = torch.min(*self.critic(h, self.actor(h)))
        return (q_expert.float() > q_policy.float()).float().mean()

    @torch.no_grad()
    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """Features ``(B, feature_dim)`` of observations for trajectory matching: the encoder, then
        the target critic's trunk (``rot_target_every_steps = 0``; ROT's own embedding is a hard
        copy of the encoder and actor trunk, :meth:`embedding_modules`)."""
        with self.autocast():
            return self.critic_target.trunk(self.encoder(obs)).float()

    # ------------------------------------------------------------------ persistence
    def persistent_parts(self) -> dict:
        parts = dict(self.modules())
        if self.with_critic:
            parts.update(critic_target=self.critic_target, critic_opt=self.critic_opt, actor_opt=self.actor_opt)
        return parts
