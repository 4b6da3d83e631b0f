"""U-Net (Ronneberger et al., 2015) adapted to the two-head world-model interface.

The classic encoder-decoder: two 3x3 conv-norm-activation layers per scale, 2x2 max pooling down
(ceil mode, so 25 -> 13 -> 7 -> 4), 2x2 transposed convolutions up, resized bilinearly to the skip's
exact size where the pooled size was odd, and skip concatenation. Base width 16 over five scales
(16 ... 256) keeps the classic 2x widening; the volume head pools the deepest features.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from wam.train.models.blocks import ConvNormAct, DeltaHeightHead, VolumeHead, resize_to
from wam.train.models.registry import register_model

__all__ = ["DoubleConv", "UNet"]


class DoubleConv(nn.Sequential):
    """Two 3x3 conv-GroupNorm-SiLU layers (the U-Net's unit at every scale)."""

    def __init__(self, in_channels: int, out_channels: int):
        super().__init__(ConvNormAct(in_channels, out_channels), ConvNormAct(out_channels, out_channels))


@register_model("unet")
class UNet(nn.Module):
    """U-Net with widths 16/32/64/128/256 (1.98 M parameters at six inputs, paper 1.98 M)."""

    paper_params = 1.98e6

    def __init__(self, in_channels: int = 6, *, widths: Sequence[int] = (16, 32, 64, 128, 256),
                 volume_hidden: int = 128):
        super().__init__()
        widths = tuple(widths)
        self.downs = nn.ModuleList(
            DoubleConv(in_channels if s == 0 else widths[s - 1], w) for s, w in enumerate(widths)
        )
        # Coarse to fine: upsample scale s + 1 to scale s, halving the channels, then fuse with the skip.
        coarse_to_fine = list(reversed(range(len(widths) - 1)))
        self.ups = nn.ModuleList(
            nn.ConvTranspose2d(widths[s + 1], widths[s], 2, stride=2) for s in coarse_to_fine
        )
        self.fuse = nn.ModuleList(DoubleConv(2 * widths[s], widths[s]) for s in coarse_to_fine)
        self.delta_h_head = DeltaHeightHead(widths[0])
        self.volume_head = VolumeHead(widths[-1], hidden=volume_hidden)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        skips = []
        h = x
        for s, down in enumerate(self.downs):
            if s > 0:
                h = F.max_pool2d(h, 2, ceil_mode=True)
            h = down(h)
            skips.append(h)
        bottom = skips.pop()
        h = bottom
        for up, fuse, skip in zip(self.ups, self.fuse, reversed(skips), strict=True):
            h = fuse(torch.cat([resize_to(up(h), skip), skip], dim=1))
        return self.delta_h_head(h), self.volume_head(bottom)
