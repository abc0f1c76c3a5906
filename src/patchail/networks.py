"""Networks of the pixel learner (DrQ-v2 style), as described in the paper's appendix.

* :class:`Encoder` - 4 conv layers, 3x3 kernels, 32 channels, first stride 2, no padding:
  84x84 -> 41 -> 39 -> 37 -> 35, i.e. a ``32 * 35 * 35 = 39200`` feature vector.
* :class:`Actor` / :class:`Critic` - each with its own trunk Linear -> LayerNorm -> Tanh
  (``feature_dim``) and MLPs of width ``hidden_dim``; the critic is a twin Q network.
"""

from __future__ import annotations

import torch
from torch import nn
import torch.nn.functional as F

from patchail.augment import random_shift  # noqa: F401  (re-exported: the learner's augmentation)
from patchail.config import check_strides, encoder_side


def orthogonal_init(module: nn.Module) -> None:
    """Orthogonal weights and zero biases for linear and conv layers (ReLU gain for convs)."""
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)
    elif isinstance(module, nn.Conv2d):
        nn.init.orthogonal_(module.weight, nn.init.calculate_gain("relu"))
        if module.bias is not None:
            nn.init.zeros_(module.bias)


def to_unit_range(obs: torch.Tensor) -> torch.Tensor:
    """uint8 pixels (or floats in [0, 255]) -> floats in [-0.5, 0.5] (float dtypes are kept)."""
    x = obs if obs.is_floating_point() else obs.float()
    return x / 255.0 - 0.5


class Encoder(nn.Module):
    """Conv encoder: ``(B, C, H, W)`` pixels -> ``(B, repr_dim)`` features.

    Four unpadded 3x3 convolutions of ``channels`` filters with ReLUs. DrQ-v2's strides are
    ``(2, 1, 1, 1)`` (config key ``encoder_strides``); a second stride of 2 quarters the cost of
    the last three layers and the feature count.
    """

    def __init__(self, in_channels: int, image_size: int, channels: int = 32,
                 strides: tuple[int, ...] = (2, 1, 1, 1)) -> None:
        super().__init__()
        strides = check_strides(strides)
        layers: list[nn.Module] = []
        for n, stride in enumerate(strides):
            # in place: the convolution's backward needs its input, not its output, so the ReLU may
            # overwrite the output; saves a fresh buffer (and its page faults) per layer
            layers += [nn.Conv2d(in_channels if n == 0 else channels, channels, 3, stride=stride),
                       nn.ReLU(inplace=True)]
        self.convs = nn.Sequential(*layers)
        side = encoder_side(image_size, strides)
        if side < 1:
            raise ValueError(f"image_size {image_size} is too small for the encoder with strides {strides}")
        self.feature_map = (channels, side, side)
        self.repr_dim = channels * side * side
        self.apply(orthogonal_init)
        self.use_memory_format(torch.channels_last)

    def use_memory_format(self, memory_format: torch.memory_format) -> "Encoder":
        """Run the convolutions in ``memory_format``. Channels-last (NHWC, the default) is the
        layout oneDNN's convolutions are fastest in, in fp32 and bf16 alike (docs/benchmarks.md);
        the features and the weights' logical layout are the same in either."""
        self.memory_format = memory_format
        return self.to(memory_format=memory_format)

    def forward_maps(self, obs: torch.Tensor) -> torch.Tensor:
        """Last conv feature maps ``(B, channels, side, side)``; used for attention maps."""
        return self.convs[1:](scaled_first_conv(self.convs[0], obs.contiguous(memory_format=self.memory_format)))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.forward_maps(obs).flatten(1)


class IdentityEncoder(nn.Module):
    """For state vectors ``(B, S)``: features are the state itself (``repr_dim = S``)."""

    def __init__(self, state_dim: int) -> None:
        super().__init__()
        self.repr_dim = state_dim

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return obs.float()


def scaled_first_conv(conv: nn.Conv2d, obs: torch.Tensor) -> torch.Tensor:
    """``conv(obs / 255 - 0.5)`` for pixel input, without materialising the scaled image.

    The affine input scaling is folded into the weights (``W / 255``, ``b - 0.5 * sum W``), which
    is exact for padding-free convolutions and saves two full passes over the batch. With zero
    padding the bias cannot absorb the shift (padded pixels must read 0, not -0.5), so the input
    is centred, ``obs - 127.5`` (exact in bf16 for integer pixels: half-integers below 128 need 8
    significant bits), and convolved with ``W / 255``: one pass fewer than scaling. The pixels are
    cast once, straight to the autocast dtype when autocast is on.
    """
    if obs.dtype.is_floating_point and not torch.is_autocast_enabled(obs.device.type):
        dtype = obs.dtype
    elif torch.is_autocast_enabled(obs.device.type):
        dtype = torch.get_autocast_dtype(obs.device.type)
    else:
        dtype = torch.float32
    weight = conv.weight / 255.0
    if conv.padding != (0, 0) and conv.padding != 0:
        centred = obs.to(dtype, copy=True).sub_(127.5)  # copy: never shift the caller's tensor
        return F.conv2d(centred, weight.to(dtype), conv.bias.to(dtype), conv.stride, conv.padding, conv.dilation,
                        conv.groups)
    bias = conv.bias - 0.5 * conv.weight.sum(dim=(1, 2, 3))
    return F.conv2d(obs.to(dtype), weight.to(dtype), bias.to(dtype), conv.stride, 0, conv.dilation, conv.groups)


def mlp(in_dim: int, hidden_dim: int, out_dim: int, layers: int = 2) -> nn.Sequential:
    """``layers`` hidden ReLU layers of width ``hidden_dim`` then a linear output."""
    mods: list[nn.Module] = []
    dim = in_dim
    for _ in range(layers):
        mods += [nn.Linear(dim, hidden_dim), nn.ReLU(inplace=True)]
        dim = hidden_dim
    mods.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*mods)


def trunk(repr_dim: int, feature_dim: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(repr_dim, feature_dim), nn.LayerNorm(feature_dim), nn.Tanh())


class Actor(nn.Module):
    """Deterministic policy head: features ``(B, repr_dim)`` -> mean action ``(B, A)`` in [-1, 1]."""

    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.trunk = trunk(repr_dim, feature_dim)
        self.policy = mlp(feature_dim, hidden_dim, action_dim)
        self.apply(orthogonal_init)

    def pre_tanh(self, h: torch.Tensor) -> torch.Tensor:
        """The unsquashed mean ``(B, A)``; ``forward`` is its tanh."""
        return self.policy(self.trunk(h))

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.pre_tanh(h))


class Critic(nn.Module):
    """Twin Q: features ``(B, repr_dim)`` and actions ``(B, A)`` -> ``(q1, q2)``, each ``(B,)``."""

    def __init__(self, repr_dim: int, action_dim: int, feature_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.trunk = trunk(repr_dim, feature_dim)
        self.q1 = mlp(feature_dim + action_dim, hidden_dim, 1)
        self.q2 = mlp(feature_dim + action_dim, hidden_dim, 1)
        self.apply(orthogonal_init)

    def forward(self, h: torch.Tensor, action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([self.trunk(h), action.to(h.dtype)], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)
