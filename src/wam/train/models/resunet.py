"""ResUNet (Zhang et al., 2018, "Road extraction by deep residual U-Net") for the two-head interface.

A U-Net whose units are residual blocks, in Zhang's layout of three encoder levels and a bridge
(widths 28/56/112/224, four scales: 50, 25, 13, 7 at ROI-10). Each scale after the first starts with a
residual block whose first 3x3 convolution has stride 2 (strided 1x1 projection on the shortcut); every
encoder scale has two residual blocks. The decoder upsamples bilinearly to the skip's exact size,
concatenates and fuses with one residual block per scale. Unlike DigNet++ there is no dilated
multi-branch bottleneck and the decoder is one block deep.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from wam.train.models.blocks import (
    ConvNormAct,
    DeltaHeightHead,
    ResidualBlock,
    VolumeHead,
    group_norm,
    resize_to,
)
from wam.train.models.registry import register_model

__all__ = ["DownResidualBlock", "ResUNet"]


class DownResidualBlock(nn.Module):
    """Residual block whose first 3x3 convolution has stride 2; the shortcut is a strided 1x1 conv-GN."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__()
        self.conv1 = ConvNormAct(in_channels, out_channels, stride=2)
        self.conv2 = ConvNormAct(out_channels, out_channels, act=False)
        self.project = nn.Sequential(
            nn.Conv2d(in_channels, out_channels, 1, stride=2), group_norm(out_channels)
        )
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv2(self.conv1(x)) + self.project(x))


@register_model("resunet")
class ResUNet(nn.Module):
    """ResUNet with widths 28/56/112/224, two encoder blocks per scale (2.82 M parameters, paper 2.82 M)."""

    paper_params = 2.82e6

    def __init__(self, in_channels: int = 6, *, widths: Sequence[int] = (28, 56, 112, 224),
                 encoder_blocks: int = 2, volume_hidden: int = 128):
        super().__init__()
        widths = tuple(widths)
        if encoder_blocks < 1:
            raise ValueError(f"ResUNet needs at least one encoder block per scale, got {encoder_blocks}")
        extra = encoder_blocks - 1
        self.stem = nn.Sequential(
            ConvNormAct(in_channels, widths[0]),
            *(ResidualBlock(widths[0], widths[0]) for _ in range(encoder_blocks)),
        )
        self.downs = nn.ModuleList(
            nn.Sequential(DownResidualBlock(widths[s - 1], widths[s]),
                          *(ResidualBlock(widths[s], widths[s]) for _ in range(extra)))
            for s in range(1, len(widths))
        )
        self.fuse = nn.ModuleList(
            ResidualBlock(widths[s + 1] + widths[s], widths[s]) for s in reversed(range(len(widths) - 1))
        )
        self.delta_h_head = DeltaHeightHead(widths[0])
        self.volume_head = VolumeHead(widths[-1], hidden=volume_hidden)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        h = self.stem(x)
        skips = [h]
        for down in self.downs:
            h = down(h)
            skips.append(h)
        bottom = skips.pop()
        h = bottom
        for fuse, skip in zip(self.fuse, reversed(skips), strict=True):
            h = fuse(torch.cat([resize_to(h, skip), skip], dim=1))
        return self.delta_h_head(h), self.volume_head(bottom)
