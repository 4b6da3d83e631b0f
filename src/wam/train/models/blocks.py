"""Layers shared by the world-model architectures: conv-GroupNorm units, residual blocks, resizing, heads.

Every block works on ``[B, C, H, W]`` tensors of any spatial size (odd ones included: 25 -> 13 -> 7)
and in either memory format; nothing loops over pixels. GroupNorm rather than BatchNorm throughout,
so a batch of one or five candidate actions at planning time is normalized exactly as in training.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F

__all__ = [
    "ConvNormAct",
    "DeltaHeightHead",
    "ResidualBlock",
    "ResidualStage",
    "VolumeHead",
    "group_norm",
    "resize_to",
]

# Upper bound on GroupNorm groups; 8 divides every width used here (16 ... 384).
MAX_GROUPS = 8


def group_norm(channels: int, *, max_groups: int = MAX_GROUPS) -> nn.GroupNorm:
    """GroupNorm with the largest group count <= ``max_groups`` that divides ``channels``."""
    groups = math.gcd(channels, max_groups)
    return nn.GroupNorm(groups, channels)


class ConvNormAct(nn.Sequential):
    """``k x k`` convolution, GroupNorm, SiLU (``act=False`` drops the SiLU)."""

    def __init__(self, in_channels: int, out_channels: int, *, kernel_size: int = 3, stride: int = 1,
                 dilation: int = 1, act: bool = True):
        padding = dilation * (kernel_size - 1) // 2
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, out_channels, kernel_size, stride=stride, padding=padding,
                      dilation=dilation),
            group_norm(out_channels),
        ]
        if act:
            layers.append(nn.SiLU())
        super().__init__(*layers)


class ResidualBlock(nn.Module):
    """Two 3x3 conv-GroupNorm layers with SiLU, plus the input (1x1-projected where channels change).

    ``y = SiLU(GN(conv(SiLU(GN(conv(x))))) + P x)``; ``P`` is the identity when ``in == out`` and
    a 1x1 convolution otherwise. ``dilation`` widens both 3x3 convolutions (padding keeps the size).
    """

    def __init__(self, in_channels: int, out_channels: int, *, dilation: int = 1):
        super().__init__()
        self.conv1 = ConvNormAct(in_channels, out_channels, dilation=dilation)
        self.conv2 = ConvNormAct(out_channels, out_channels, dilation=dilation, act=False)
        self.project = (
            nn.Identity() if in_channels == out_channels else nn.Conv2d(in_channels, out_channels, 1)
        )
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv2(self.conv1(x)) + self.project(x))


class ResidualStage(nn.Sequential):
    """``blocks`` residual blocks at one scale; the first maps ``in_channels`` to ``out_channels``."""

    def __init__(self, in_channels: int, out_channels: int, *, blocks: int, dilation: int = 1):
        if blocks < 1:
            raise ValueError(f"a residual stage needs at least one block, got {blocks}")
        super().__init__(*(
            ResidualBlock(in_channels if i == 0 else out_channels, out_channels, dilation=dilation)
            for i in range(blocks)
        ))


def resize_to(x: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    """Bilinearly resample ``x`` to the spatial size of ``like`` (a no-op when they already agree).

    The decoder's skips have the encoder's exact sizes (13 from 25, 7 from 13), which a fixed factor of
    two cannot reach, so every upsampling goes to the skip's size.
    """
    size = like.shape[-2:]
    if x.shape[-2:] == size:
        return x
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


class DeltaHeightHead(nn.Module):
    """Linear 1x1 convolution to one channel: normalized signed terrain change, no output activation."""

    def __init__(self, in_channels: int):
        super().__init__()
        self.conv = nn.Conv2d(in_channels, 1, 1)

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        return self.conv(features).squeeze(1)


class VolumeHead(nn.Module):
    """Global average pooling, Linear ``in -> hidden``, SiLU, Linear ``hidden -> 1``, Softplus (>= 0)."""

    def __init__(self, in_channels: int, *, hidden: int = 128):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(in_channels, hidden), nn.SiLU(), nn.Linear(hidden, 1))

    def forward(self, features: torch.Tensor) -> torch.Tensor:
        pooled = features.mean(dim=(-2, -1))
        return F.softplus(self.mlp(pooled)).squeeze(-1)
