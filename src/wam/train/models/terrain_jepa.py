"""Terrain-JEPA: joint-embedding predictive world model for action-conditioned height-map transitions.

I-JEPA / V-JEPA learn by predicting, in latent space, the features a slowly moving (EMA) target
encoder gives the part of the signal the context does not show. Here the hidden part is the scoop's
outcome:

* **context encoder** E_theta: the DigNet++ Large encoder over the pre-scoop input ``x`` (terrain and
  action maps, any channel subset), giving skips and a latent map z (7 x 7 x 256 at ROI-10);
* **predictor** P_phi: a pre-norm transformer over the latent positions (a depthwise 3x3 conv gives
  positions, so any ROI size works), predicting the post-scoop latent z_hat = P(z);
* **target encoder** E_xi: the same encoder with EMA weights xi <- m xi + (1 - m) theta (no
  gradients), applied to the post-scoop view: the same input ``x`` plus the true terrain change
  delta_h, which enters through one extra stem channel. That channel's 3x3 kernel is a fixed random
  projection (a buffer; the context view never carries delta_h, so it could never learn it), as
  MoCo v3 freezes its patch projection. Height + delta_h is the post-scoop terrain; where the height
  channel is ablated the target still encodes delta_h, so every input subset works unchanged.
* **latent loss** (``auxiliary_loss``): smooth L1 between z_hat and the layer-normed stop-gradient
  target over every latent position that covers a valid pixel.
* **heads** for evaluation: the DigNet++ decoder (context skips, z_hat at the bottom) with the 1x1
  delta_h head, and the pooled Softplus volume head on z_hat.

At inference only E_theta, P_phi, the decoder and the heads run. ``paper_params`` is compared with
the trained parameters (13.07 M at six inputs); the EMA target (5.10 M elements) is kept as buffers so
``parameters()`` and optimizers never see it, and ``wam models`` lists it separately.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.func import functional_call
from torch.nn import functional as F

from wam.train.models.blocks import DeltaHeightHead, VolumeHead
from wam.train.models.dignet import DigNetDecoder, DigNetEncoder
from wam.train.models.registry import register_model

__all__ = ["EmaCopy", "LatentPredictor", "TerrainJEPA"]


class EmaCopy(nn.Module):
    """An exponential-moving-average copy of a module's parameters, held as buffers (no gradients).

    Buffers follow ``.to(device)`` and ``state_dict`` (so a checkpoint keeps the target), but are not
    parameters: optimizers, gradient checks and parameter counts leave them out.
    """

    def __init__(self, source: nn.Module):
        super().__init__()
        self._names = [name for name, _ in source.named_parameters()]
        for name, param in source.named_parameters():
            self.register_buffer(self._key(name), param.detach().clone())

    @staticmethod
    def _key(name: str) -> str:
        return name.replace(".", "__")

    def weights(self) -> dict[str, torch.Tensor]:
        """The EMA weights under the source module's parameter names (for ``functional_call``)."""
        return {name: getattr(self, self._key(name)) for name in self._names}

    @torch.no_grad()
    def update(self, source: nn.Module, *, momentum: float) -> None:
        """``xi <- momentum * xi + (1 - momentum) * theta`` for every parameter of ``source``."""
        targets = [getattr(self, self._key(name)) for name in self._names]
        params = [p.detach() for _, p in source.named_parameters()]
        torch._foreach_lerp_(targets, params, 1.0 - momentum)

    def numel(self) -> int:
        return sum(b.numel() for b in self.buffers())


class LatentPredictor(nn.Module):
    """Pre-norm transformer over the positions of a latent map, residual to its input, layer-normed out.

    A depthwise 3x3 convolution adds position information (conditional positional encoding), so the
    predictor has no fixed token count and runs at 4 x 4 (ROI-5), 7 x 7 (ROI-10) or 19 x 19 (Global-60).
    """

    def __init__(self, channels: int, *, depth: int = 8, heads: int = 8, mlp_ratio: float = 4.0):
        super().__init__()
        self.position = nn.Conv2d(channels, channels, 3, padding=1, groups=channels)
        self.layers = nn.ModuleList(
            nn.TransformerEncoderLayer(channels, heads, int(channels * mlp_ratio), dropout=0.0,
                                       activation="gelu", batch_first=True, norm_first=True)
            for _ in range(depth)
        )
        self.norm = nn.LayerNorm(channels)

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        b, c, h, w = z.shape
        tokens = (z + self.position(z)).flatten(2).transpose(1, 2)  # [B, h*w, C]
        for layer in self.layers:
            tokens = layer(tokens)
        tokens = self.norm(tokens)
        return tokens.transpose(1, 2).reshape(b, c, h, w)


@register_model("terrain-jepa")
class TerrainJEPA(nn.Module):
    """Terrain-JEPA (paper 12.91 M parameters); see the module docstring for the design."""

    paper_params = 12.91e6

    def __init__(self, in_channels: int = 6, *, widths: tuple[int, ...] = (32, 64, 128, 256),
                 encoder_blocks: int = 3, decoder_blocks: int = 3, predictor_depth: int = 8,
                 predictor_heads: int = 8, ema_momentum: float = 0.996, volume_hidden: int = 128):
        super().__init__()
        if not 0.0 <= ema_momentum <= 1.0:
            raise ValueError(f"ema_momentum must lie in [0, 1], got {ema_momentum}")
        self.ema_momentum = float(ema_momentum)
        self.context_encoder = DigNetEncoder(in_channels, widths=widths, blocks=encoder_blocks)
        self.predictor = LatentPredictor(widths[-1], depth=predictor_depth, heads=predictor_heads)
        self.decoder = DigNetDecoder(widths=widths, blocks=decoder_blocks)
        self.delta_h_head = DeltaHeightHead(widths[0])
        self.volume_head = VolumeHead(widths[-1], hidden=volume_hidden)
        self.target_encoder = EmaCopy(self.context_encoder)
        # Fixed random stem kernel for the delta_h channel of the target view (Kaiming-uniform, as
        # nn.Conv2d initialises its weights, drawn from the torch RNG so a seed fixes it).
        kernel = torch.empty(widths[0], 1, 3, 3)
        nn.init.kaiming_uniform_(kernel, a=math.sqrt(5))
        self.register_buffer("change_embed", kernel)
        self._cache: tuple[torch.Tensor, torch.Tensor] | None = None

    def _predict_latent(self, x: torch.Tensor) -> tuple[list[torch.Tensor], torch.Tensor]:
        skips, z = self.context_encoder(x)
        return skips, self.predictor(z)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        skips, z_hat = self._predict_latent(x)
        # Keep the predicted latent of this training step so auxiliary_loss(x, ...) on the same batch
        # does not run the context encoder a second time.
        self._cache = (x, z_hat) if (self.training and torch.is_grad_enabled()) else None
        return self.delta_h_head(self.decoder(z_hat, skips)), self.volume_head(z_hat)

    @torch.no_grad()
    def target_latent(self, x: torch.Tensor, delta_h_n: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """Layer-normed latent of the post-scoop view (``x`` plus valid ``delta_h_n``), no gradients."""
        change = torch.where(valid.bool(), torch.nan_to_num(delta_h_n), 0.0).to(x.dtype)
        stem_residual = F.conv2d(change.unsqueeze(1), self.change_embed.to(x.dtype), padding=1)
        _, z = functional_call(self.context_encoder, self.target_encoder.weights(), (x,),
                               {"stem_residual": stem_residual})
        return F.layer_norm(z.transpose(1, -1), (z.shape[1],)).transpose(1, -1)

    def auxiliary_loss(self, x: torch.Tensor, delta_h_target_n: torch.Tensor,
                       valid: torch.Tensor) -> torch.Tensor:
        """JEPA latent prediction loss: smooth L1 (beta 1) between the predicted and the EMA target
        latent, averaged over latent positions whose receptive cell holds a valid pixel."""
        if self._cache is not None and self._cache[0] is x:
            z_hat = self._cache[1]
        else:
            z_hat = self._predict_latent(x)[1]
        self._cache = None
        target = self.target_latent(x, delta_h_target_n, valid)
        covered = F.adaptive_max_pool2d(valid.to(z_hat.dtype).unsqueeze(1), z_hat.shape[-2:])
        error = F.smooth_l1_loss(z_hat, target.to(z_hat.dtype), beta=1.0, reduction="none")
        per_position = error.mean(1, keepdim=True)
        return (per_position * covered).sum() / covered.sum().clamp_min(1.0)

    def after_optimizer_step(self) -> None:
        """Move the EMA target encoder towards the context encoder."""
        self.target_encoder.update(self.context_encoder, momentum=self.ema_momentum)

    def ema_numel(self) -> int:
        """Elements of the EMA target encoder (buffers, not counted as trained parameters)."""
        return self.target_encoder.numel()
