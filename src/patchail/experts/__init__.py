"""Experts that make demonstrations: scripted controllers and state-based learners, described
by an ``expert.json`` (:mod:`patchail.experts.spec`)."""

from patchail.experts.cartpole import CartpoleSwingUpExpert, SwingUpParams
from patchail.experts.spec import EXPERT_FILE, ExpertError, expert_factory, read_expert_spec, write_expert_spec

__all__ = ["EXPERT_FILE", "CartpoleSwingUpExpert", "ExpertError", "SwingUpParams", "expert_factory",
           "read_expert_spec", "write_expert_spec"]
