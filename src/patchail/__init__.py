"""patchail: visual imitation learning with patch rewards (PatchAIL, ICLR 2023).

Subpackages: :mod:`patchail.envs` (pixel environments), :mod:`patchail.data` (replay),
:mod:`patchail.demos` (demonstrations), :mod:`patchail.agents` (DrQ-v2 and the imitation methods),
:mod:`patchail.rewards` (discriminators and the paper's reward equations),
:mod:`patchail.training` (trainer, checkpoints); docs/architecture.md shows the layers.

The reward API is importable from the top level; it needs only torch (no simulator).
:class:`PatchailError` is the base of every error a user can fix.
"""

from patchail.errors import PatchailError

__version__ = "0.1.0"

_REWARD_API = ("PatchDiscriminator", "patch_grid", "reward_from_logits", "aggregate_patch_rewards",
               "patch_similarity", "gradient_penalty")

__all__ = ["PatchailError", *_REWARD_API]


def __getattr__(name: str):
    # Lazy, so `import patchail` stays cheap and never imports torch or MuJoCo by itself.
    if name in _REWARD_API:
        from patchail import rewards

        return getattr(rewards, name)
    raise AttributeError(f"module 'patchail' has no attribute {name!r}")
