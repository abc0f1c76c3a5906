"""patchail: visual imitation learning with patch rewards (PatchAIL, ICLR 2023).

Subpackages: :mod:`patchail.envs` (pixel environments), :mod:`patchail.data` (replay),
:mod:`patchail.agents` (DrQ-v2), :mod:`patchail.training` (trainer, checkpoints).
"""

__version__ = "0.1.0"
