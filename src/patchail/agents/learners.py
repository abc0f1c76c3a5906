"""Base learners by name: the RL algorithms an imitation method trains with its rewards.

The second axis of the imitation core, independent of the method: any method of
:mod:`patchail.agents.registry` composes with any :class:`~patchail.agents.learner.Learner` here.
"""

from __future__ import annotations

import torch

from patchail.agents.dqn import DuelingDQNAgent
from patchail.agents.drqv2 import DrQV2Agent
from patchail.agents.learner import Learner
from patchail.config import Config, ConfigError, parse_strides
from patchail.domains import domain_of

#: Learners by name.
LEARNERS: dict[str, type[Learner]] = {"drqv2": DrQV2Agent, "dqn": DuelingDQNAgent}


def learner_name(cfg: Config) -> str:
    """The base learner of a run: config key ``learner``, else its task domain's (Dueling DQN for
    the Atari games, DrQ-v2 for continuous control)."""
    name = cfg.learner or domain_of(cfg.task).learner
    if name not in LEARNERS:
        raise ConfigError(f"config key 'learner' must be empty or one of {', '.join(LEARNERS)}, got {name!r}")
    return name


def make_learner(obs_shape: tuple[int, ...], action_dim: int, cfg: Config, with_critic: bool = True) -> Learner:
    """The run's base learner; ``with_critic=False`` builds only what acting and BC need."""
    return LEARNERS[learner_name(cfg)](obs_shape, action_dim, cfg, with_critic=with_critic)


def make_encoder(obs_shape: tuple[int, ...], cfg: Config) -> torch.nn.Module:
    """A fresh conv encoder of the run's learner kind for ``(C, H, W)`` observations (what
    indep-enc's discriminator owns): the Nature-CNN of Dueling DQN, the DrQ-v2 encoder."""
    return LEARNERS[learner_name(cfg)].make_encoder(obs_shape, cfg)


def patch_variant(cfg: Config) -> str:
    """The patch discriminator's geometry for the run's domain: ``"atari"`` (19x19 patches on 84 px)
    or ``"dmc"``."""
    return domain_of(cfg.task).patch_variant


def patch_strides(cfg: Config) -> tuple[int, ...] | None:
    """``disc_strides`` as a tuple, or ``None`` for the domain's own (:func:`patch_variant`)."""
    return parse_strides(cfg.disc_strides) if cfg.disc_strides else None
