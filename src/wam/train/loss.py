"""The paper's joint terrain-volume loss (section "Joint Terrain-Volume World Model").

With the valid mask ``M_p`` and the changed-region indicator ``I_p = 1{|delta_h_p| >= tau_H}``, pixel
weights are ``w_p = M_p (1 + 4 I_p)``: changed pixels count five times. The terrain loss is the
weighted L1 of normalized terrain change over ``max(sum_p w_p, 1)`` (summed over every pixel of the
batch); the volume loss a SmoothL1 (beta 1) of normalized volume over the labelled samples, divided by
``max(sum_i r_i, 1)``; ``L = L_H + lambda_V L_V`` with ``lambda_V = 1``.

Everything here works on normalized tensors: ``tau_n = tau_H / s_H`` is the threshold in those units.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = ["CHANGE_WEIGHT", "LossParts", "pixel_weights", "terrain_loss", "volume_loss", "world_model_loss"]

# Extra weight of a changed pixel: w = 1 + 4 I, so changed pixels weigh five times.
CHANGE_WEIGHT = 4.0


@dataclass
class LossParts:
    """The loss and its terms (0-d tensors; ``total`` carries the gradient)."""

    total: torch.Tensor
    terrain: torch.Tensor
    volume: torch.Tensor
    auxiliary: torch.Tensor


def pixel_weights(delta_h_target_n: torch.Tensor, valid: torch.Tensor, *, tau_n: float,
                  change_weight: float = CHANGE_WEIGHT) -> torch.Tensor:
    """``w_p = M_p (1 + 4 I_p)`` with ``I_p = |delta_h_p| >= tau``; float32, same shape as the target.

    Args:
        delta_h_target_n: Normalized true terrain change (delta_h / s_H); any value on invalid cells.
        valid: Valid mask M_p (bool or 0/1).
        tau_n: Changed-region threshold in normalized units (tau_H / s_H).
        change_weight: The 4 of ``1 + 4 I``.
    """
    mask = valid.bool()
    # NaN on an invalid cell compares False, and the mask zeroes it anyway.
    changed = (delta_h_target_n.abs() >= tau_n) & mask
    return mask.float() + change_weight * changed.float()


def terrain_loss(delta_h_pred_n: torch.Tensor, delta_h_target_n: torch.Tensor, valid: torch.Tensor, *,
                 tau_n: float, change_weight: float = CHANGE_WEIGHT) -> torch.Tensor:
    """``L_H = sum_p w_p |pred_p - target_p| / max(sum_p w_p, 1)`` over the whole batch."""
    w = pixel_weights(delta_h_target_n, valid, tau_n=tau_n, change_weight=change_weight)
    # torch.where, not a product: an invalid cell may hold NaN and NaN * 0 is NaN.
    err = torch.where(w > 0, (delta_h_pred_n.float() - delta_h_target_n.float()).abs(),
                      torch.zeros((), device=w.device))
    return (w * err).sum() / w.sum().clamp_min(1.0)


def volume_loss(volume_pred_n: torch.Tensor, volume_target_n: torch.Tensor, volume_valid: torch.Tensor, *,
                beta: float = 1.0) -> torch.Tensor:
    """``L_V = sum_i r_i SL1_beta(pred_i - target_i) / max(sum_i r_i, 1)``."""
    r = volume_valid.bool()
    target = torch.where(r, volume_target_n.float(), volume_pred_n.detach().float())
    per = F.smooth_l1_loss(volume_pred_n.float(), target, beta=beta, reduction="none")
    per = torch.where(r, per, torch.zeros((), device=per.device))
    return per.sum() / r.float().sum().clamp_min(1.0)


def world_model_loss(delta_h_pred_n: torch.Tensor, volume_pred_n: torch.Tensor,
                     delta_h_target_n: torch.Tensor, volume_target_n: torch.Tensor,
                     valid: torch.Tensor, volume_valid: torch.Tensor, *, tau_n: float,
                     lambda_v: float = 1.0, auxiliary: torch.Tensor | None = None) -> LossParts:
    """``L = L_H + lambda_V L_V`` (+ a model's auxiliary loss, such as Terrain-JEPA's latent term).

    Args:
        delta_h_pred_n: ``[B, R, R]`` predicted normalized terrain change.
        volume_pred_n: ``[B]`` predicted normalized loaded volume.
        delta_h_target_n: ``[B, R, R]`` true normalized terrain change.
        volume_target_n: ``[B]`` true normalized loaded volume.
        valid: ``[B, R, R]`` valid mask M_p.
        volume_valid: ``[B]`` r_i.
        tau_n: tau_H / s_H.
        lambda_v: Volume weight (the paper: 1).
        auxiliary: Optional extra 0-d loss term added as is.
    """
    lt = terrain_loss(delta_h_pred_n, delta_h_target_n, valid, tau_n=tau_n)
    lv = volume_loss(volume_pred_n, volume_target_n, volume_valid)
    aux = auxiliary.float() if auxiliary is not None else torch.zeros((), device=lt.device)
    return LossParts(lt + lambda_v * lv + aux, lt, lv, aux)
