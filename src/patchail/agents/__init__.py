"""Pixel RL learners. DrQ-v2 for continuous control."""

from patchail.agents.drqv2 import DrQV2Agent, sample_clipped

__all__ = ["DrQV2Agent", "sample_clipped"]
