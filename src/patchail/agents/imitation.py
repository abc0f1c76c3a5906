"""Imitation learners: DrQ-v2 on a discriminator's reward (PatchAIL and the AIL baselines), and BC.

One :meth:`ImitationAgent.update` does, in order (section 3 and the appendix of the paper):

1. a discriminator step on expert ``(s, s')`` pairs from the demonstrations against agent pairs
   from replay (Eq. 4 on every patch, plus the gradient penalty);
2. reward relabelling: the *updated* discriminator scores each one-step pair inside the sampled
   n-step returns, so every reward comes from the current discriminator and agent pairs are one
   agent step apart exactly like the expert pairs (Eq. 5, and Eq. 9 / 10 for PatchAIL-W / -B);
3. a DrQ-v2 critic step on those rewards and an actor step, optionally plus an annealed BC term.

The replay of an imitation run stores reward 0: the true reward never reaches the learner.
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from patchail.agents.drqv2 import DrQV2Agent, adam
from patchail.augment import disc_augment
from patchail.config import PATCH_METHODS, Config, parse_schedule
from patchail.rewards import (EncoderDiscriminator, LatentDiscriminator, PatchDiscriminator, aggregate_patch_rewards,
                              gradient_penalty, patch_discriminator_loss, patch_similarity, patchail_b_reward,
                              patchail_w_reward, reward_from_logits)


def bc_loss(actor, h_expert: torch.Tensor, expert_action: torch.Tensor) -> torch.Tensor:
    """Mean squared error between the actor's mean action on expert features ``(B, D)`` and the
    expert's actions ``(B, A)``."""
    return F.mse_loss(actor(h_expert).float(), expert_action.float())


class ImitationAgent(DrQV2Agent):
    """DrQ-v2 whose reward is computed by a discriminator (``cfg.method`` in ``AIL_METHODS``).

    Args:
        obs_shape: ``(3k, H, W)`` pixel observations.
        action_dim: action size.
        cfg: the run config; imitation fields select the discriminator, reward and regulariser.
    """

    disc_metric_keys = ("disc/loss", "disc/penalty", "disc/expert_acc", "disc/agent_acc", "disc/expert_logit",
                        "disc/agent_logit", "disc/reward", "disc/similarity", "train/bc_loss", "train/bc_weight")

    def __init__(self, obs_shape: tuple[int, int, int], action_dim: int, cfg: Config) -> None:
        super().__init__(obs_shape, action_dim, cfg)
        self.metric_keys = self.metric_keys + self.disc_metric_keys
        channels, size = obs_shape[0], obs_shape[1]
        n_obs = 2 if cfg.disc_pair else 1
        self.disc_channels = channels // cfg.frame_stack * cfg.disc_frames if cfg.disc_frames else channels
        self.feature_encoder = None
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(cfg.seed + 7919)  # independent of the learner's initial weights
            if cfg.method in PATCH_METHODS:
                w = cfg.disc_width
                disc = PatchDiscriminator(n_obs * self.disc_channels, cfg.disc_kernel_size, channels=(w, 2 * w, 4 * w))
            elif cfg.method == "shared-enc":
                disc = LatentDiscriminator(self.encoder.repr_dim, cfg.disc_hidden_dim, cfg.feature_dim, cfg.disc_pair)
                if cfg.feature_target_every_steps > 0:
                    self.feature_encoder = copy.deepcopy(self.encoder).requires_grad_(False)
            elif cfg.method == "indep-enc":
                disc = EncoderDiscriminator(channels, size, cfg.disc_hidden_dim, cfg.feature_dim,
                                            cfg.encoder_channels, cfg.disc_pair)
            else:
                raise ValueError(f"ImitationAgent needs an AIL method, got {cfg.method!r}")
        self.disc = disc.to(self.device)
        self.disc_opt = adam(self.disc.parameters(), cfg.disc_lr)
        self.bc_weight = parse_schedule(f"linear({cfg.bc_weight},0,{cfg.bc_anneal_steps})")
        self._feature_copies = 0

    # ------------------------------------------------------------------ discriminator input
    def pixel_pairs(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """``(B, 3k, H, W)`` x 2 -> the pixels the discriminator judges: ``(B, 6k, H, W)`` pairs, or
        ``next_obs`` alone for ``disc_pair=False``; with ``disc_frames=f`` only the newest ``f``
        frames of each (``(B, 6f, H, W)`` / ``(B, 3f, H, W)``)."""
        c = self.disc_channels
        if c != obs.shape[1]:
            obs, next_obs = obs[:, -c:], next_obs[:, -c:]
        return torch.cat([obs, next_obs], 1) if self.cfg.disc_pair else next_obs

    def disc_input(self, pixels: torch.Tensor) -> torch.Tensor:
        """Pixels from :meth:`pixel_pairs` -> the discriminator's input (features for shared-enc)."""
        if self.cfg.method != "shared-enc":
            return pixels
        encoder = self.latent_parts()[0]
        n = 2 if self.cfg.disc_pair else 1
        b, c = pixels.shape[0], pixels.shape[1] // n
        with torch.no_grad(), self.autocast():  # detached: the discriminator never trains the encoder
            h = encoder(pixels.reshape(b * n, c, *pixels.shape[2:]))
        return h.float().view(b, -1)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Discriminator logits: ``(B, P, P)`` patches, or ``(B,)`` for the encoder-based baselines."""
        with self.autocast():
            return self.disc(x).float()

    # ------------------------------------------------------------------ 1. discriminator
    def update_discriminator(self, expert_pixels: torch.Tensor, agent_pixels: torch.Tensor) -> dict:
        """One step of Eq. 4 plus the gradient penalty on augmented expert and agent pixel pairs
        ``(B_E, C, H, W)`` and ``(B, C, H, W)`` (uint8)."""
        cfg = self.cfg
        n = min(len(expert_pixels), len(agent_pixels))
        xe = self.disc_input(disc_augment(expert_pixels, cfg.disc_aug, self.generator))
        xa = self.disc_input(disc_augment(agent_pixels, cfg.disc_aug, self.generator))
        ze, za = self.logits(xe), self.logits(xa)
        loss = patch_discriminator_loss(ze, za)
        if cfg.gp_coef > 0:
            with self.autocast():
                penalty = gradient_penalty(self.disc, xe[:n], xa[:n], cfg.gp_coef, generator=self.generator)
        else:
            penalty = torch.zeros((), device=self.device)
        self.disc_opt.zero_grad(set_to_none=True)
        (loss + penalty).backward()
        self.disc_opt.step()
        ze, za = ze.detach(), za.detach()
        return {"disc/loss": loss.detach(), "disc/penalty": penalty.detach(),
                "disc/expert_acc": (ze > 0).float().mean(), "disc/agent_acc": (za < 0).float().mean(),
                "disc/expert_logit": ze.mean(), "disc/agent_logit": za.mean()}

    # ------------------------------------------------------------------ 2. rewards
    @torch.no_grad()
    def pair_rewards(self, pixels: torch.Tensor, expert_logits: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Reward of each judged pair, ``(N, C, H, W)`` -> ``(N,)``, and its similarity ``(N,)``.

        Patch methods: ``Aggr(h(D))`` (Eq. 5), weighted (Eq. 9) or shifted (Eq. 10) by the
        similarity to the expert logits ``(E, P, P)``; baselines: ``h(D)`` of the scalar logit.
        """
        cfg = self.cfg
        z = self.logits(self.disc_input(pixels))
        h = reward_from_logits(z, cfg.reward_kind)
        if z.dim() == 1:
            return cfg.reward_scale * h, torch.ones_like(h)
        aggregated = aggregate_patch_rewards(h, cfg.aggregation)
        if cfg.method == "patchail":
            return cfg.reward_scale * aggregated, torch.ones_like(aggregated)
        sim = patch_similarity(z, expert_logits, cfg.similarity)
        if cfg.method == "patchail-w":
            reward = patchail_w_reward(sim, aggregated, cfg.sim_lambda)
        else:
            reward = patchail_b_reward(sim, aggregated, cfg.sim_lambda)
        return cfg.reward_scale * reward, sim

    @torch.no_grad()
    def relabel(self, obs_seq: torch.Tensor, pair_weight: torch.Tensor,
                expert_pixels: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """n-step imitation reward ``(B,)`` of a replay batch and the mean similarity.

        ``obs_seq`` ``(B, n + 1, 3k, H, W)`` and ``pair_weight`` ``(B, n)`` come from
        :meth:`ReplayBuffer.pair_sequence`: ``R = sum_j pair_weight_j * r(s_{t+j}, s_{t+j+1})``.
        """
        b, n1 = obs_seq.shape[:2]
        if self.cfg.method in ("shared-enc", "indep-enc"):
            r = self.latent_sequence_rewards(obs_seq)
            return (r * pair_weight).sum(1), torch.ones((), device=r.device)
        s = obs_seq[:, :-1].reshape(b * (n1 - 1), *obs_seq.shape[2:])
        s2 = obs_seq[:, 1:].reshape(b * (n1 - 1), *obs_seq.shape[2:])
        expert_logits = None
        if self.cfg.method in ("patchail-w", "patchail-b"):
            expert_logits = self.logits(self.disc_input(expert_pixels))  # the expert pool, unaugmented
        r, sim = self.pair_rewards(self.pixel_pairs(s, s2), expert_logits)
        r, sim = r.view(b, n1 - 1), sim.view(b, n1 - 1)
        return (r * pair_weight).sum(1), sim[:, 0].mean()

    @torch.no_grad()
    def latent_sequence_rewards(self, obs_seq: torch.Tensor) -> torch.Tensor:
        """Encoder baselines: per-pair rewards ``(B, n)`` from ``(B, n + 1, 3k, H, W)``, encoding
        each of the ``n + 1`` observations once instead of twice (the pairs share them)."""
        cfg = self.cfg
        b, n1 = obs_seq.shape[:2]
        encoder, head = self.latent_parts()
        with self.autocast():
            h = encoder(obs_seq.reshape(b * n1, *obs_seq.shape[2:])).view(b, n1, -1)
            x = torch.cat([h[:, :-1], h[:, 1:]], -1) if cfg.disc_pair else h[:, 1:]
            z = head(x.reshape(b * (n1 - 1), -1).float()).float()
        return cfg.reward_scale * reward_from_logits(z, cfg.reward_kind).view(b, n1 - 1)

    # ------------------------------------------------------------------ 3. learner
    def update_actor_bc(self, h: torch.Tensor, step: int, expert_obs: torch.Tensor | None,
                        expert_action: torch.Tensor | None) -> dict:
        """The actor step, plus ``w(step) * BC`` on expert features when ``bc_weight > 0``."""
        weight = self.bc_weight(step)
        if weight <= 0 or expert_obs is None:
            return self.update_actor(h, step)
        with torch.no_grad(), self.autocast():
            h_expert = self.encoder(self.augment(expert_obs))  # only the critic trains the encoder
        with self.autocast():
            bc = bc_loss(self.actor, h_expert, expert_action)
        metrics = self.update_actor(h, step, extra_loss=weight * bc)
        metrics.update({"train/bc_loss": bc.detach(), "train/bc_weight": torch.tensor(weight)})
        return metrics

    def update(self, batch: dict[str, torch.Tensor], expert: dict[str, torch.Tensor], step: int) -> dict:  # type: ignore[override]
        """One imitation update.

        Args:
            batch: an agent replay batch with ``pairs=True`` (its stored rewards are ignored).
            expert: an expert batch with ``next_obs_1`` (and ``action`` for BC).
            step: the agent step (schedules).
        """
        cfg = self.cfg
        batch, expert = self.to_device(batch), self.to_device(expert)
        self.maybe_refresh_features(step)
        expert_pixels = self.pixel_pairs(expert["obs"], expert["next_obs_1"])
        agent_seq = batch["obs_seq"]
        agent_pixels = self.pixel_pairs(agent_seq[:, 0], agent_seq[:, 1])[: cfg.disc_batch_size]
        metrics = self.update_discriminator(expert_pixels, agent_pixels)
        reward, sim = self.relabel(agent_seq, batch["pair_weight"], expert_pixels)
        obs, next_obs = self.augment(batch["obs"]), self.augment(batch["next_obs"])
        critic_metrics, h = self.update_critic(obs, batch["action"], reward, batch["discount"], next_obs, step)
        metrics.update(critic_metrics)
        metrics.update(self.update_actor_bc(h, step, expert["obs"] if cfg.bc_weight > 0 else None,
                                            expert.get("action")))
        self.soft_update_target()
        metrics["train/batch_reward"] = reward.mean()
        metrics["disc/reward"] = reward.mean()
        metrics["disc/similarity"] = sim
        return metrics

    def latent_parts(self):
        """Encoder baselines: ``(encoder, head)`` such that the logit of a pair is
        ``head(cat(encoder(s), encoder(s')))`` (``head(encoder(s'))`` without pairs)."""
        if self.cfg.method == "indep-enc":
            return self.disc.encoder, self.disc.latent
        if self.cfg.method == "shared-enc":
            return (self.feature_encoder or self.encoder), self.disc
        raise ValueError(f"method {self.cfg.method!r} has a patch discriminator, not an encoder and a head")

    def maybe_refresh_features(self, step: int) -> None:
        """shared-enc: copy the critic encoder into the discriminator's feature processor every
        ``feature_target_every_steps`` agent steps (the paper's "target feature processor")."""
        every = self.cfg.feature_target_every_steps
        if self.feature_encoder is None:
            return
        due = step // every
        if due > self._feature_copies:
            self.feature_encoder.load_state_dict(self.encoder.state_dict())
            self._feature_copies = due

    def train(self, training: bool = True) -> None:
        super().train(training)
        self.disc.train(training)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        state = super().state_dict()
        state.update(disc=self.disc.state_dict(), disc_opt=self.disc_opt.state_dict(),
                     feature_copies=self._feature_copies)
        if self.feature_encoder is not None:
            state["feature_encoder"] = self.feature_encoder.state_dict()
        return state

    def load_state_dict(self, state: dict) -> None:
        super().load_state_dict(state)
        self.disc.load_state_dict(state["disc"])
        self.disc_opt.load_state_dict(state["disc_opt"])
        self._feature_copies = int(state["feature_copies"])
        if self.feature_encoder is not None:
            self.feature_encoder.load_state_dict(state["feature_encoder"])


class BCAgent(DrQV2Agent):
    """Behaviour cloning from pixels: encoder + actor regress the expert's actions (``method="bc"``).

    Offline: :meth:`update` uses only expert data. The critic of the base class is built but never
    trained (it keeps one checkpoint layout for every method).
    """

    metric_keys = ("train/bc_loss",)

    def __init__(self, obs_shape: tuple[int, int, int], action_dim: int, cfg: Config) -> None:
        super().__init__(obs_shape, action_dim, cfg)
        self.actor_opt = adam(list(self.encoder.parameters()) + list(self.actor.parameters()), cfg.lr)

    def update(self, batch, expert: dict[str, torch.Tensor], step: int) -> dict:  # type: ignore[override]
        expert = self.to_device(expert)
        with self.autocast():
            h = self.encoder(self.augment(expert["obs"]))
            loss = bc_loss(self.actor, h, expert["action"])
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        return {"train/bc_loss": loss.detach()}
