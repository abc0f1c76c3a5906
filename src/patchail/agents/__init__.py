"""Pixel learners: DrQ-v2 for continuous control, and the imitation agents built on it."""

from patchail.agents.drqv2 import DrQV2Agent, sample_clipped
from patchail.agents.imitation import BCAgent, ImitationAgent

__all__ = ["BCAgent", "DrQV2Agent", "ImitationAgent", "sample_clipped"]
