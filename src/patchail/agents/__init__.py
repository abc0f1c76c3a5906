"""Learners and imitation methods.

:class:`DrQV2Agent` is the base learner for continuous control; the imitation methods
(:mod:`patchail.agents.methods`, listed in :mod:`patchail.agents.registry`) are subclasses of
:class:`ImitationAgent`, which composes a base learner with a method's discriminator and reward.
"""

from patchail.agents.drqv2 import DrQV2Agent, sample_clipped
from patchail.agents.imitation import ImitationAgent
from patchail.agents.learners import LEARNERS, make_learner
from patchail.agents.methods import (ROT, BehaviourCloning, IndependentEncoderAIL, PatchAIL, PatchAILB, PatchAILW,
                                     SharedEncoderAIL)
from patchail.agents.registry import IMITATION_METHODS, METHODS, is_imitation, method_class, methods_where
from patchail.config import Config


def make_agent(obs_shape: tuple[int, ...], action_dim: int, cfg: Config):
    """The agent of a run: the base learner for ``method="rl"``, else the imitation method's class."""
    if is_imitation(cfg.method):
        return method_class(cfg.method)(obs_shape, action_dim, cfg)
    return make_learner(obs_shape, action_dim, cfg)


__all__ = ["BehaviourCloning", "DrQV2Agent", "IMITATION_METHODS", "ImitationAgent", "IndependentEncoderAIL",
           "LEARNERS", "METHODS", "ROT", "PatchAIL", "PatchAILB", "PatchAILW", "SharedEncoderAIL", "is_imitation",
           "make_agent", "make_learner", "method_class", "methods_where", "sample_clipped"]
