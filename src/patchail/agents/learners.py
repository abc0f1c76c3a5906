"""Base learners: the RL algorithms an imitation method trains with its rewards.

The second axis of the imitation core, independent of the method: any method of
:mod:`patchail.agents.registry` composes with any learner here. A learner provides
``act(obs, step, eval_mode)``, ``update(batch, step)`` on true rewards,
``update_on_rewards(batch, reward, step, actor_extra)`` on a method's rewards,
``bc_loss(obs, action, train_encoder)``, ``policy_parameters()``, ``modules()``, ``encoder``,
``augment``, ``autocast``, ``generator``, ``train(mode)`` and ``state_dict``/``load_state_dict``
(see :class:`~patchail.agents.drqv2.DrQV2Agent`, the reference).
"""

from __future__ import annotations

import torch

from patchail.agents.dqn import DuelingDQNAgent, NatureEncoder
from patchail.agents.drqv2 import DrQV2Agent
from patchail.config import Config, is_atari_task, parse_strides
from patchail.networks import Encoder

#: Learners by name.
LEARNERS = {"drqv2": DrQV2Agent, "dqn": DuelingDQNAgent}


def learner_name(cfg: Config) -> str:
    """The base learner of a run: Dueling DQN for the Atari games, DrQ-v2 for continuous control."""
    return "dqn" if is_atari_task(cfg.task) else "drqv2"


def make_learner(obs_shape: tuple[int, ...], action_dim: int, cfg: Config, with_critic: bool = True) -> DrQV2Agent:
    """The run's base learner; ``with_critic=False`` builds only what acting and BC need."""
    return LEARNERS[learner_name(cfg)](obs_shape, action_dim, cfg, with_critic=with_critic)


def make_encoder(obs_shape: tuple[int, ...], cfg: Config) -> torch.nn.Module:
    """A fresh conv encoder of the run's learner kind for ``(C, H, W)`` observations (what
    indep-enc's discriminator owns): the Nature-CNN for Atari, the DrQ-v2 encoder otherwise."""
    if learner_name(cfg) == "dqn":
        return NatureEncoder(obs_shape[0], obs_shape[1])
    return Encoder(obs_shape[0], obs_shape[1], cfg.encoder_channels, parse_strides(cfg.encoder_strides))


def patch_variant(cfg: Config) -> str:
    """The patch discriminator's geometry for the run's domain: ``"atari"`` (19x19 patches on 84 px)
    or ``"dmc"``."""
    return "atari" if is_atari_task(cfg.task) else "dmc"


def patch_strides(cfg: Config) -> tuple[int, ...] | None:
    """``disc_strides`` as a tuple, or ``None`` for the domain's own (:func:`patch_variant`)."""
    return parse_strides(cfg.disc_strides) if cfg.disc_strides else None
