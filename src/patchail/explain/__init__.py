"""Explanations of trained discriminators: patch-reward heatmaps on pixels, attention, GradCAM, videos."""

from patchail.explain.maps import (attention_weighted, coverage, grad_cam, pixel_reward_map,
                                   spatial_attention)

__all__ = ["ExplainError", "attention_weighted", "coverage", "explain_run", "grad_cam", "pixel_reward_map",
           "spatial_attention"]


def __getattr__(name: str):
    # Lazy: the runner pulls in the simulator and the agents; the maps need only torch.
    if name in ("explain_run", "ExplainError"):
        from patchail.explain import run

        return getattr(run, name)
    raise AttributeError(f"module 'patchail.explain' has no attribute {name!r}")
