"""What the base learners share: how an imitation method's extra term enters the actor loss.

An imitation method hands the learner an :class:`ActorTerm` between the critic and the actor
step (``update_on_rewards(..., actor_extra=...)``). The actor loss is then
``-q_weight * mean Q + loss`` (DrQ-v2), or the TD loss plus ``loss`` (Dueling DQN, which has no
actor and takes ``q_weight = 1`` only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch


@dataclass(frozen=True)
class ActorTerm:
    """An imitation method's addition to the actor loss: ``loss`` (a scalar depending on the
    actor) is added, and the Q term is multiplied by ``q_weight`` (a float or a scalar tensor)."""

    loss: torch.Tensor
    q_weight: float | torch.Tensor = 1.0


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
