"""The base-learner interface, and what the learners share.

:class:`Learner` is what an imitation method trains with its rewards (the second axis of the
imitation core, independent of the method): DrQ-v2 (:mod:`patchail.agents.drqv2`) for
continuous control and Dueling DQN (:mod:`patchail.agents.dqn`) for Atari implement it.

An imitation method hands the learner an :class:`ActorTerm` between the critic and the actor
step (``update_on_rewards(..., actor_extra=...)``). The actor loss is then
``-q_weight * mean Q + loss`` (DrQ-v2), or the TD loss plus ``loss`` (Dueling DQN, which has no
actor and takes ``q_weight = 1`` only).
"""

from __future__ import annotations

import abc
import contextlib
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

from patchail.config import Config
from patchail.data.batches import ReplayBatch


def adam(params, lr: float) -> torch.optim.Adam:
    """Adam with the fused kernel: one pass over all parameters instead of a loop of small ops
    per tensor (faster for the many small tensors of these networks; docs/benchmarks.md measures it)."""
    return torch.optim.Adam(params, lr=lr, fused=True)


@dataclass(frozen=True)
class ActorTerm:
    """An imitation method's addition to the actor loss: ``loss`` (a scalar depending on the
    actor) is added, and the Q term is multiplied by ``q_weight`` (a float or a scalar tensor)."""

    loss: torch.Tensor
    q_weight: float | torch.Tensor = 1.0

    @property
    def scales_q(self) -> bool:
        """Whether the Q term is multiplied by something other than the plain float 1 (a tensor
        weight counts: its value is not read on the host)."""
        return not (isinstance(self.q_weight, float) and self.q_weight == 1.0)


class Learner(abc.ABC):
    """A base learner: acts, updates on true or given rewards, clones, and checkpoints.

    Its checkpoint state is :meth:`persistent_parts` (networks, targets, optimizers, by name)
    plus its random :attr:`generator`. ``metric_keys`` lists the keys of the metric dicts that
    :meth:`update` returns (detached tensors: no host sync in the hot path).
    """

    cfg: Config  #: the run's config, ``auto`` values resolved
    device: torch.device
    generator: torch.Generator  #: the run's one random stream: augmentation, noise, penalties
    encoder: torch.nn.Module
    metric_keys: tuple[str, ...] = ()

    @classmethod
    @abc.abstractmethod
    def make_encoder(cls, obs_shape: tuple[int, ...], cfg: Config) -> torch.nn.Module:
        """A fresh conv encoder of this learner's kind for ``(C, H, W)`` observations."""

    # ------------------------------------------------------------------ acting and learning
    @abc.abstractmethod
    def act(self, obs: np.ndarray, step: int, eval_mode: bool) -> np.ndarray:
        """The action for one observation (exploration noise unless ``eval_mode``)."""

    @abc.abstractmethod
    def update_on_rewards(self, batch: ReplayBatch, reward: torch.Tensor, step: int,
                          actor_extra: Callable[[], ActorTerm | None] | None = None) -> dict[str, torch.Tensor]:
        """One learner step on ``batch`` with the n-step ``reward`` ``(B,)`` given by the caller."""

    def update(self, batch: ReplayBatch, step: int) -> dict[str, torch.Tensor]:
        """One update on the true rewards of a replay batch (see :meth:`ReplayBuffer.sample`)."""
        batch = batch.to(self.device)
        metrics = self.update_on_rewards(batch, batch.reward, step)
        metrics["train/batch_reward"] = batch.reward.mean()
        return metrics

    @abc.abstractmethod
    def bc_loss(self, obs: torch.Tensor, action: torch.Tensor, train_encoder: bool) -> torch.Tensor:
        """Behaviour cloning loss of the expert's ``action`` on augmented ``obs``."""

    @abc.abstractmethod
    def q_filter(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """ROT's soft Q-filter: the share of states ``obs`` where ``action`` beats the policy's."""

    @abc.abstractmethod
    def embed(self, obs: torch.Tensor) -> torch.Tensor:
        """Features of observations from the learner's slowly moving networks (ROT's cost)."""

    @abc.abstractmethod
    def embedding_modules(self) -> tuple[torch.nn.Module, torch.nn.Module]:
        """``(encoder, trunk)`` that ROT copies to embed observations."""

    @abc.abstractmethod
    def policy_snapshot(self) -> torch.nn.Module:
        """A frozen copy of the policy, observations -> actions."""

    @abc.abstractmethod
    def modules(self) -> dict[str, torch.nn.Module]:
        """The trained networks by name (what a divergence check inspects)."""

    @abc.abstractmethod
    def policy_parameters(self) -> list[torch.nn.Parameter]:
        """What behaviour cloning trains."""

    @abc.abstractmethod
    def persistent_parts(self) -> dict:
        """Everything a checkpoint holds besides the generator, by name."""

    @abc.abstractmethod
    def augment(self, obs: torch.Tensor) -> torch.Tensor:
        """The learner's augmentation of a batch of observations."""

    # ------------------------------------------------------------------ shared
    def autocast(self):
        """bf16 autocast of network forwards where the run's precision is bf16 (losses stay fp32)."""
        if self.cfg.precision == "bf16":
            return torch.autocast(device_type=self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def train(self, training: bool = True) -> None:
        for m in self.modules().values():
            m.train(training)

    def state_dict(self) -> dict:
        state = {name: part.state_dict() for name, part in self.persistent_parts().items()}
        state["generator"] = self.generator.get_state()
        return state

    def load_state_dict(self, state: dict) -> None:
        for name, part in self.persistent_parts().items():
            part.load_state_dict(state[name])
        self.generator.set_state(state["generator"].cpu())  # RNG states are CPU byte tensors


class FrozenPolicy(torch.nn.Module):
    """A network without gradients that maps observations to actions under a learner's autocast;
    ``greedy``: its output is Q-values, and the action is their argmax index ``(B, 1)``."""

    def __init__(self, net: torch.nn.Module, autocast, greedy: bool = False) -> None:
        super().__init__()
        self.net = net.requires_grad_(False).eval()
        self._autocast = autocast
        self.greedy = greedy

    @torch.no_grad()
    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        with self._autocast():
            out = self.net(obs).float()
        return out.argmax(1, keepdim=True) if self.greedy else out


def gaussian_log_likelihood(mean: torch.Tensor, action: torch.Tensor, std: float) -> torch.Tensor:
    """``log N(action; mean, std^2 I)`` summed over the action dimensions: ``(B, A)`` x 2 -> ``(B,)``,
    ``sum_d -(a_d - mu_d)^2 / (2 std^2) - log std - log(2 pi) / 2``."""
    z = (action.float() - mean.float()) / std
    return (-0.5 * z.pow(2) - math.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)


def bc_actor_term(learner, obs: torch.Tensor, action: torch.Tensor, weight, form: str, coef: float,
                  std: float) -> tuple[ActorTerm, torch.Tensor]:
    """The BC term of an actor loss at weight ``w`` (a float, or a scalar tensor such as ROT's
    Q-filter), on expert observations ``(B, 3k, H, W)`` and actions ``(B, A)``, with the
    learner's features detached (only the critic trains the encoder):

    * ``added-mse``: ``-mean Q + c * w * MSE(mu(s_E), a_E)``;
    * ``mixed-logprob``: ``-(1 - w) * mean Q - c * w * mean_i log N(a_E,i; mu(s_E,i), std)`` with
      the log-likelihood summed over action dimensions (ROT's and the PatchAIL authors' code).

    Returns the term and the BC loss to log (the MSE, or the negative log-likelihood).
    """
    if form == "added-mse":
        bc = learner.bc_loss(obs, action, train_encoder=False)
        return ActorTerm((coef * weight) * bc), bc.detach()
    if form == "mixed-logprob":
        log_lik = gaussian_log_likelihood(learner.bc_mean(obs), action, std).mean()
        return ActorTerm(-(coef * weight) * log_lik, q_weight=1.0 - weight), -log_lik.detach()
    raise ValueError(f"BC actor loss must be added-mse or mixed-logprob, got {form!r}")
