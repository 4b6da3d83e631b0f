"""The proposal DDPM's network: a terrain encoder and a FiLM-conditioned residual MLP (torch).

Imported by :class:`wam.plan.diffusion.ProposalModel` when a model is built, so importing
:mod:`wam.plan.diffusion` does not import torch.
"""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from wam.geometry.action import ACTION_DIM
from wam.plan.diffusion import CONDITION_EXTENT_M, DiffusionConfig

__all__ = ["ProposalNet", "TerrainEncoder"]


class TerrainEncoder(nn.Module):
    """Height (B, n, n) [m] -> normalized height + unit normals -> conv features (B, terrain_dim)."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        self.register_buffer("h_mean", torch.tensor(cfg.height_mean_m, dtype=torch.float32))
        self.register_buffer("h_std", torch.tensor(cfg.height_std_m, dtype=torch.float32))
        self.cell_m = CONDITION_EXTENT_M / cfg.cells
        # Narrow channels: the encoder dominates the training cost on a CPU, and a pile's shape on a
        # 1 m grid needs little capacity.
        chans = (4, 16, 32, 32, 32)
        layers = []
        for cin, cout in itertools.pairwise(chans):
            layers += [nn.Conv2d(cin, cout, 3, stride=2, padding=1), nn.SiLU()]
        self.conv = nn.Sequential(*layers)
        side = cfg.cells
        for _ in range(4):
            side = (side + 1) // 2
        # Flatten (not pool) the coarse map: where the pile is matters to the action.
        self.proj = nn.Linear(chans[-1] * side * side, cfg.terrain_dim)

    def forward(self, height_m):
        h = torch.nan_to_num(height_m, nan=0.0)
        # Normals from central differences on the coarse grid (x is axis 1, y axis 2).
        gx = torch.gradient(h, spacing=self.cell_m, dim=1)[0]
        gy = torch.gradient(h, spacing=self.cell_m, dim=2)[0]
        inv = torch.rsqrt(1.0 + gx * gx + gy * gy)
        hn = torch.where(torch.isnan(height_m), torch.zeros_like(h), (h - self.h_mean) / self.h_std)
        x = torch.stack([hn, -gx * inv, -gy * inv, inv - 1.0], dim=1)
        return self.proj(self.conv(x).flatten(1))

class ProposalNet(nn.Module):
    """The noise prediction eps(a_k, k, terrain, c): FiLM-conditioned residual MLP over the action."""

    def __init__(self, cfg: DiffusionConfig):
        super().__init__()
        self.encoder = TerrainEncoder(cfg)
        ctx_dim = cfg.time_dim + cfg.terrain_dim + 32
        self.cond = nn.Sequential(nn.Linear(2, 32), nn.SiLU())
        self.ctx = nn.Sequential(nn.Linear(ctx_dim, cfg.hidden), nn.SiLU())
        self.inp = nn.Linear(ACTION_DIM, cfg.hidden)
        self.film = nn.ModuleList(nn.Linear(cfg.hidden, cfg.hidden) for _ in range(cfg.blocks))
        self.blocks = nn.ModuleList(
            nn.Sequential(nn.Linear(cfg.hidden, cfg.hidden), nn.SiLU(), nn.Linear(cfg.hidden, cfg.hidden))
            for _ in range(cfg.blocks)
        )
        self.out = nn.Linear(cfg.hidden, ACTION_DIM)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)
        half = cfg.time_dim // 2
        freqs = torch.exp(-math.log(1000.0) * torch.arange(half, dtype=torch.float32) / half)
        self.register_buffer("freqs", freqs)

    def time_embedding(self, k):
        arg = k.float()[:, None] * self.freqs[None]
        return torch.cat([torch.sin(arg), torch.cos(arg)], dim=1)

    def context(self, k, terrain_feat, cond):
        """Per-sample conditioning shifts (blocks, B, hidden) of the residual blocks."""
        ctx = self.ctx(torch.cat([self.time_embedding(k), terrain_feat, self.cond(cond)], dim=1))
        return [f(ctx) for f in self.film]

    def eps_from_context(self, x, shifts):
        h = self.inp(x)
        for blk, s in zip(self.blocks, shifts, strict=True):
            h = h + blk(torch.nn.functional.silu(h) + s)
        return self.out(torch.nn.functional.silu(h))

    def forward(self, x, k, height_m, cond):
        return self.eps_from_context(x, self.context(k, self.encoder(height_m), cond))
