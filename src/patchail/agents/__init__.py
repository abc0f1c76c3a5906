"""Learners and imitation methods.

Every base learner is a :class:`Learner` (:class:`DrQV2Agent` for continuous control, Dueling
DQN for Atari); the imitation methods (:mod:`patchail.agents.methods`, listed in
:mod:`patchail.agents.registry`) are subclasses of :class:`ImitationAgent`, which composes a base
learner with a method, and of :class:`AdversarialAgent` where the method has a discriminator.
"""

from patchail.agents.drqv2 import DrQV2Agent, sample_clipped
from patchail.agents.imitation import AdversarialAgent, ImitationAgent
from patchail.agents.learner import Learner
from patchail.agents.learners import LEARNERS, make_learner
from patchail.agents.methods import (ROT, BehaviourCloning, IndependentEncoderAIL, PatchAIL, PatchAILB, PatchAILW,
                                     SharedEncoderAIL)
from patchail.agents.registry import (IMITATION_METHODS, METHODS, check_config, config_from_dict, is_imitation,
                                      make_config, method_class, methods_where)
from patchail.config import Config


def make_agent(obs_shape: tuple[int, ...], action_dim: int, cfg: Config) -> ImitationAgent | Learner:
    """The agent of a run: the base learner for ``method="rl"``, else the imitation method's class."""
    if is_imitation(cfg.method):
        return method_class(cfg.method)(obs_shape, action_dim, cfg)
    return make_learner(obs_shape, action_dim, cfg)


__all__ = ["AdversarialAgent", "BehaviourCloning", "DrQV2Agent", "Learner", "check_config", "config_from_dict",
           "make_config", "IMITATION_METHODS", "ImitationAgent", "IndependentEncoderAIL",
           "LEARNERS", "METHODS", "ROT", "PatchAIL", "PatchAILB", "PatchAILW", "SharedEncoderAIL", "is_imitation",
           "make_agent", "make_learner", "method_class", "methods_where", "sample_clipped"]
