"""DigNet++ (Large and Small): the paper's joint two-head terrain-change and loaded-volume predictor.

A residual U-shaped network: a 3x3 stem, a four-scale residual encoder with stride-2 downsampling
(50^2 x 32, 25^2 x 64, 13^2 x 128, 7^2 x 256 at ROI-10), a dilated multi-branch bottleneck that widens
the receptive field over the whole ROI, and a residual decoder that upsamples bilinearly to each skip's
exact size. Two heads share the network: a linear 1x1 delta_h head on the finest decoder features and a
pooled MLP with Softplus for the loaded volume on the bottleneck.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from wam.train.models.blocks import (
    ConvNormAct,
    DeltaHeightHead,
    ResidualBlock,
    ResidualStage,
    VolumeHead,
    group_norm,
    resize_to,
)
from wam.train.models.registry import register_model

__all__ = ["DigNet", "DigNetBottleneck", "DigNetDecoder", "DigNetEncoder", "DigNetL", "DigNetS"]


class DigNetEncoder(nn.Module):
    """Stem and residual encoder; returns the skips (finest first) and the bottleneck input.

    Scale 0 runs at the input resolution; each later scale starts with a stride-2 3x3 conv-GN-SiLU
    that also widens the channels, followed by ``blocks`` residual blocks at that scale.
    """

    def __init__(self, in_channels: int, *, widths: Sequence[int], blocks: int):
        super().__init__()
        self.widths = tuple(widths)
        self.stem_conv = nn.Conv2d(in_channels, self.widths[0], 3, padding=1)
        self.stem_norm = group_norm(self.widths[0])
        self.stem_act = nn.SiLU()
        self.downs = nn.ModuleList(
            ConvNormAct(self.widths[s - 1], self.widths[s], stride=2) for s in range(1, len(self.widths))
        )
        self.stages = nn.ModuleList(ResidualStage(w, w, blocks=blocks) for w in self.widths)

    def forward(self, x: torch.Tensor, *, stem_residual: torch.Tensor | None = None
                ) -> tuple[list[torch.Tensor], torch.Tensor]:
        """``stem_residual`` (same shape as the stem output) is added before the stem's GroupNorm:
        Terrain-JEPA's target view injects its extra channel there."""
        h = self.stem_conv(x)
        if stem_residual is not None:
            h = h + stem_residual
        h = self.stages[0](self.stem_act(self.stem_norm(h)))
        skips = [h]
        for down, stage in zip(self.downs, self.stages[1:], strict=True):
            h = stage(down(h))
            skips.append(h)
        return skips[:-1], skips[-1]


class DigNetBottleneck(nn.Module):
    """Residual branches with different dilations, concatenated, 1x1-projected back, added to the input.

    Dilations 1, 2, 4 on the 7 x 7 map of ROI-10 reach 5, 9 and 17 cells per block: together they see
    the whole ROI, which is what the volume head pools.
    """

    def __init__(self, channels: int, *, dilations: Sequence[int] = (1, 2, 4)):
        super().__init__()
        self.branches = nn.ModuleList(ResidualBlock(channels, channels, dilation=d) for d in dilations)
        self.project = ConvNormAct(channels * len(self.branches), channels, kernel_size=1, act=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.project(torch.cat([branch(x) for branch in self.branches], dim=1))


class DigNetDecoder(nn.Module):
    """Bilinear upsampling to each skip, concatenation, then ``blocks`` residual blocks per scale."""

    def __init__(self, *, widths: Sequence[int], blocks: int):
        super().__init__()
        widths = tuple(widths)
        # Coarse to fine: scale s receives the features of scale s + 1 and its own skip.
        self.stages = nn.ModuleList(
            ResidualStage(widths[s + 1] + widths[s], widths[s], blocks=blocks)
            for s in reversed(range(len(widths) - 1))
        )

    def forward(self, bottom: torch.Tensor, skips: Sequence[torch.Tensor]) -> torch.Tensor:
        h = bottom
        for stage, skip in zip(self.stages, reversed(skips), strict=True):
            h = stage(torch.cat([resize_to(h, skip), skip], dim=1))
        return h


class DigNet(nn.Module):
    """DigNet++ with configurable widths and depth; see :class:`DigNetL` and :class:`DigNetS`.

    ``forward(x)`` takes normalized inputs ``[B, C_in, R, R]`` and returns the normalized terrain
    change ``[B, R, R]`` and the normalized loaded volume ``[B]`` (>= 0).
    """

    paper_params: float = 0.0

    def __init__(self, in_channels: int = 6, *, widths: Sequence[int] = (32, 64, 128, 256),
                 encoder_blocks: int = 3, decoder_blocks: int = 3, dilations: Sequence[int] = (1, 2, 4),
                 volume_hidden: int = 128):
        super().__init__()
        self.encoder = DigNetEncoder(in_channels, widths=widths, blocks=encoder_blocks)
        self.bottleneck = DigNetBottleneck(widths[-1], dilations=dilations)
        self.decoder = DigNetDecoder(widths=widths, blocks=decoder_blocks)
        self.delta_h_head = DeltaHeightHead(widths[0])
        self.volume_head = VolumeHead(widths[-1], hidden=volume_hidden)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        skips, bottom = self.encoder(x)
        context = self.bottleneck(bottom)
        return self.delta_h_head(self.decoder(context, skips)), self.volume_head(context)


@register_model("dignet-l")
class DigNetL(DigNet):
    """DigNet++ Large exactly as the paper: widths 32/64/128/256, three residual blocks per encoder
    and decoder scale, bottleneck dilations 1/2/4 (10.49 M parameters at six inputs)."""

    paper_params = 10.48e6

    def __init__(self, in_channels: int = 6):
        super().__init__(in_channels, widths=(32, 64, 128, 256), encoder_blocks=3, decoder_blocks=3,
                         volume_hidden=128)


@register_model("dignet-s")
class DigNetS(DigNet):
    """DigNet++ Small: the same topology at widths 16/32/64/128, two blocks per scale, a 64-unit
    volume MLP."""

    paper_params = 2.11e6

    def __init__(self, in_channels: int = 6):
        super().__init__(in_channels, widths=(16, 32, 64, 128), encoder_blocks=2, decoder_blocks=2,
                         volume_hidden=64)
