"""Experts that make demonstrations: scripted controllers and state-based learners."""

from patchail.experts.cartpole import CartpoleSwingUpExpert, SwingUpParams

__all__ = ["CartpoleSwingUpExpert", "SwingUpParams"]
