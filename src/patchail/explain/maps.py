"""Maps from a discriminator back onto pixels: patch rewards, spatial attention and GradCAM.

All maps are ``(B, H, W)`` float tensors on the frame's pixel grid.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from patchail.rewards.discriminators import PatchGeometry


def coverage(geometry: PatchGeometry) -> torch.Tensor:
    """``(H, P)`` 0/1 matrix: ``[y, i] = 1`` when pixel row ``y`` lies in patch row ``i``'s receptive field.

    Receptive fields are squares, so one matrix serves rows and columns.
    """
    cov = torch.zeros(geometry.image_size, geometry.grid)
    for i in range(geometry.grid):
        top, _, bottom, _ = geometry.patch_box(i, 0)
        cov[top:bottom, i] = 1.0
    return cov


def pixel_reward_map(patch_values: torch.Tensor, geometry: PatchGeometry) -> torch.Tensor:
    """Every pixel gets the mean of the patch values whose receptive field covers it.

    ``patch_values`` ``(B, P, P)`` -> ``(B, H, W)`` with ``H = W = geometry.image_size``. With the
    coverage matrix ``C`` ``(H, P)`` the sum over covering patches is ``C V C^T`` and their count
    ``C 1 C^T``; pixels no patch sees (none for the paper's layers) get 0.
    """
    if patch_values.shape[-2:] != (geometry.grid, geometry.grid):
        raise ValueError(f"patch values {tuple(patch_values.shape)} do not match a {geometry.grid}x{geometry.grid} grid")
    cov = coverage(geometry).to(patch_values.device, torch.float32)
    values = patch_values.float()
    total = cov @ values @ cov.T
    count = cov.sum(1)[:, None] * cov.sum(1)[None, :]
    return torch.where(count > 0, total / count.clamp_min(1.0), torch.zeros_like(total))


def spatial_attention(features: torch.Tensor, image_size: int) -> torch.Tensor:
    """The paper's attention map of a layer: channel-mean ``|activation|``, softmax over space,
    resized (bilinear) to the image. ``(B, C, h, w)`` -> ``(B, H, W)``: a distribution over the
    ``h x w`` grid, upsampled (a uniform map is ``1 / (h * w)`` everywhere)."""
    b, _, h, w = features.shape
    energy = features.float().abs().mean(1).flatten(1)  # (B, h*w)
    attn = torch.softmax(energy, dim=1).view(b, 1, h, w)
    return F.interpolate(attn, size=(image_size, image_size), mode="bilinear", align_corners=False)[:, 0]


#: GradCAM labels of a discriminator: the expert class (its logit ``z``) and the agent class (``-z``).
GRADCAM_LABELS = ("expert", "non-expert")


def grad_cam(feature_maps: torch.Tensor, logits: torch.Tensor, image_size: int, label: str = "expert") -> torch.Tensor:
    """GradCAM (Selvaraju et al.) of scalar logits ``(B,)`` w.r.t. feature maps ``(B, C, h, w)``
    that produced them: ``ReLU(sum_c mean_xy(dS/dA_c) * A_c)`` for the class score ``S = z``
    (``label="expert"``) or ``S = -z`` (``"non-expert"``: the logit of 1 - D), resized to
    ``(B, H, W)``, each map divided by its maximum (all-zero maps stay zero)."""
    if label not in GRADCAM_LABELS:
        raise ValueError(f"GradCAM label must be one of {GRADCAM_LABELS}, got {label!r}")
    score = logits if label == "expert" else -logits
    (grads,) = torch.autograd.grad(score.sum(), feature_maps, retain_graph=True)
    weights = grads.float().mean(dim=(2, 3), keepdim=True)
    cam = F.relu((weights * feature_maps.float()).sum(1, keepdim=True))
    cam = F.interpolate(cam, size=(image_size, image_size), mode="bilinear", align_corners=False)[:, 0]
    peak = cam.flatten(1).max(1).values.clamp_min(1e-12)
    return (cam / peak[:, None, None]).detach()


def attention_weighted(reward_map: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Reward map ``(B, H, W)`` weighted by an attention map of the same shape, the weights
    normalised to mean 1 per sample (so the map keeps the reward's units)."""
    w = attention / attention.flatten(1).mean(1).clamp_min(1e-12)[:, None, None]
    return reward_map * w
