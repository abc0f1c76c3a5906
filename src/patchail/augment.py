"""Image augmentations for the learner and the discriminators (batches ``(B, C, H, W)``).

``random_shift`` (DrQ-v2; the paper's default everywhere) and, for the discriminator ablation of
the appendix, ``random_cutout``, ``random_crop_resize`` and ``rand_augment`` restricted to
geometric operations (the channels are stacks of frames, so colour operations do not apply).
Every function draws from ``generator`` and keeps the input dtype.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from patchail.options import DiscAugmentation, choices

DISC_AUGMENTATIONS = choices(DiscAugmentation)


def random_shift(x: torch.Tensor, pad: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Random-shift augmentation: replicate-pad by ``pad``, crop back at a random offset.

    Each sample of ``x`` ``(B, C, H, W)`` gets its own integer shift in ``[-pad, pad]`` on both
    axes. Replicate padding followed by a crop equals indexing with clamped coordinates, so the
    padded image is never built; the dtype (uint8 included) is kept.
    """
    if pad <= 0:
        return x
    b, c, h, w = x.shape
    shifts = torch.randint(-pad, pad + 1, (b, 2), device=x.device, generator=generator)
    rows = (torch.arange(h, device=x.device)[None] + shifts[:, 0:1]).clamp_(0, h - 1)  # (B, H)
    cols = (torch.arange(w, device=x.device)[None] + shifts[:, 1:2]).clamp_(0, w - 1)  # (B, W)
    # One gather over the flattened image instead of one per axis: a single pass over memory.
    index = (rows[:, :, None] * w + cols[:, None, :]).view(b, 1, h * w)  # (B, 1, H*W)
    flat = x.reshape(b, c, h * w)
    return torch.gather(flat, 2, index.expand(b, c, h * w)).view(b, c, h, w)


def random_cutout(x: torch.Tensor, size: int, generator: torch.Generator | None = None) -> torch.Tensor:
    """Zero one random ``size x size`` square per sample (the same square across channels)."""
    b, _, h, w = x.shape
    top = torch.randint(0, h - size + 1, (b, 1, 1), device=x.device, generator=generator)
    left = torch.randint(0, w - size + 1, (b, 1, 1), device=x.device, generator=generator)
    rows = torch.arange(h, device=x.device).view(1, h, 1)
    cols = torch.arange(w, device=x.device).view(1, 1, w)
    hole = (rows >= top) & (rows < top + size) & (cols >= left) & (cols < left + size)  # (B, H, W)
    return x.masked_fill(hole[:, None], 0)


def _affine(x: torch.Tensor, theta: torch.Tensor) -> torch.Tensor:
    """Resample ``x`` with per-sample affine maps ``theta`` ``(B, 2, 3)`` (bilinear, border pad)."""
    grid = F.affine_grid(theta, list(x.shape), align_corners=False)
    out = F.grid_sample(x.float(), grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out.round().clamp(0, 255).to(x.dtype) if x.dtype == torch.uint8 else out.to(x.dtype)


def random_crop_resize(x: torch.Tensor, min_scale: float = 0.8, generator: torch.Generator | None = None) -> torch.Tensor:
    """Crop a random square of side ``s * H`` (``s ~ U(min_scale, 1)``) and resize it back."""
    b = x.shape[0]
    u = torch.rand(b, 3, device=x.device, generator=generator)
    scale = min_scale + (1 - min_scale) * u[:, 0]
    tx, ty = (1 - scale) * (2 * u[:, 1] - 1), (1 - scale) * (2 * u[:, 2] - 1)
    theta = torch.zeros(b, 2, 3, device=x.device)
    theta[:, 0, 0], theta[:, 1, 1], theta[:, 0, 2], theta[:, 1, 2] = scale, scale, tx, ty
    return _affine(x, theta)


def rand_augment(x: torch.Tensor, ops: int = 2, magnitude: float = 0.3,
                 generator: torch.Generator | None = None) -> torch.Tensor:
    """RandAugment without colour operations: ``ops`` random geometric ops per sample.

    The ops are identity, rotation (up to ``30 * magnitude`` degrees), shear (up to
    ``magnitude``) and translation (up to ``magnitude / 2`` of the image), composed as one
    affine map per sample.
    """
    b = x.shape[0]
    theta = torch.eye(3, device=x.device).repeat(b, 1, 1)
    for _ in range(ops):
        which = torch.randint(0, 4, (b,), device=x.device, generator=generator)
        sign = torch.rand(b, device=x.device, generator=generator) * 2 - 1
        m = torch.eye(3, device=x.device).repeat(b, 1, 1)
        angle = sign * math.radians(30 * magnitude)
        rot = which == 1
        m[rot, 0, 0], m[rot, 0, 1] = torch.cos(angle[rot]), -torch.sin(angle[rot])
        m[rot, 1, 0], m[rot, 1, 1] = torch.sin(angle[rot]), torch.cos(angle[rot])
        shear = which == 2
        m[shear, 0, 1] = sign[shear] * magnitude
        move = which == 3
        m[move, 0, 2] = sign[move] * magnitude
        theta = m @ theta
    return _affine(x, theta[:, :2])


def disc_augment(x: torch.Tensor, kind: str, generator: torch.Generator | None = None) -> torch.Tensor:
    """The discriminator augmentation named ``kind`` (one of ``DISC_AUGMENTATIONS``)."""
    if kind == "shift":
        return random_shift(x, 4, generator)
    if kind == "cutout":
        return random_cutout(x, max(1, x.shape[-1] // 4), generator)
    if kind == "crop_resize":
        return random_crop_resize(x, generator=generator)
    if kind == "randaugment":
        return rand_augment(x, generator=generator)
    if kind == "none":
        return x
    raise ValueError(f"disc augmentation must be one of {DISC_AUGMENTATIONS}, got {kind!r}")
