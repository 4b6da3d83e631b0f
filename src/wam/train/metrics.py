"""Prediction metrics in physical units (metres, m^3), pooled over a whole split.

- ``terrain_mae_m``: mean |predicted - true delta_h| over every valid pixel of the ROI.
- ``changed_mae_m``: the same over the true changed region (valid, |delta_h| >= tau_H).
- ``changed_iou``: |P & T| / |P | T| of the predicted changed region P (|predicted| >= tau_H) and the
  true one T, both restricted to valid pixels, pooled over the split (a per-sample mean is undefined
  for samples that change nothing).
- ``volume_mae_m3``: mean |predicted - true V| over samples with a volume label (r_i = 1).

Sums accumulate in float64 on the tensors' device, so evaluation needs one host sync at the end.

``reference_baselines`` gives the two predictors that need no model, the yardstick that makes a row
of one domain readable beside another's: "no change" (delta_h = 0, so its terrain MAE is the mean
|delta_h| of the split) and "the train split's mean volume" for every scoop.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

__all__ = [
    "METRIC_NAMES",
    "MetricAccumulator",
    "compute_metrics",
    "reference_baselines",
    "train_mean_volume_m3",
]

METRIC_NAMES = ("terrain_mae_m", "changed_mae_m", "changed_iou", "volume_mae_m3", "volume_bias_m3")


class MetricAccumulator:
    """Running sums for the metrics; ``update`` per batch, ``compute`` at the end.

    Args:
        tau_h_m: Changed-region threshold tau_H, metres.
    """

    _KEYS = ("abs_sum", "valid_n", "changed_abs_sum", "changed_n", "inter", "union",
             "vol_abs_sum", "vol_err_sum", "vol_n", "samples")

    def __init__(self, *, tau_h_m: float):
        self.tau_h_m = float(tau_h_m)
        self._sums: torch.Tensor | None = None

    def update(self, delta_h_pred_m: torch.Tensor, delta_h_true_m: torch.Tensor, valid: torch.Tensor,
               volume_pred_m3: torch.Tensor, volume_true_m3: torch.Tensor,
               volume_valid: torch.Tensor) -> None:
        """Add a batch: ``[B, R, R]`` terrain change (m), ``[B]`` volumes (m^3) and the masks."""
        mask = valid.bool()
        pred = delta_h_pred_m.double()
        true = torch.where(mask, delta_h_true_m.double(), torch.zeros((), dtype=torch.float64,
                                                                       device=mask.device))
        err = torch.where(mask, (pred - true).abs(), torch.zeros((), dtype=torch.float64, device=mask.device))
        t_changed = mask & (true.abs() >= self.tau_h_m)
        p_changed = mask & (pred.abs() >= self.tau_h_m)
        r = volume_valid.bool()
        verr = torch.where(r, volume_pred_m3.double() - volume_true_m3.double(),
                           torch.zeros((), dtype=torch.float64, device=r.device))
        sums = torch.stack([
            err.sum(), mask.sum().double(),
            torch.where(t_changed, err, torch.zeros_like(err)).sum(), t_changed.sum().double(),
            (t_changed & p_changed).sum().double(), (t_changed | p_changed).sum().double(),
            verr.abs().sum(), verr.sum(), r.sum().double(),
            torch.tensor(float(mask.shape[0]), dtype=torch.float64, device=mask.device),
        ])
        self._sums = sums if self._sums is None else self._sums + sums.to(self._sums.device)

    def compute(self) -> dict[str, float]:
        """The metrics (NaN where a denominator is zero) and the counts behind them."""
        if self._sums is None:
            s = dict.fromkeys(self._KEYS, 0.0)
        else:
            s = dict(zip(self._KEYS, self._sums.cpu().tolist(), strict=True))

        def ratio(a: float, b: float) -> float:
            return a / b if b > 0 else math.nan

        return {
            "terrain_mae_m": ratio(s["abs_sum"], s["valid_n"]),
            "changed_mae_m": ratio(s["changed_abs_sum"], s["changed_n"]),
            "changed_iou": ratio(s["inter"], s["union"]),
            "volume_mae_m3": ratio(s["vol_abs_sum"], s["vol_n"]),
            "volume_bias_m3": ratio(s["vol_err_sum"], s["vol_n"]),
            "n_samples": int(s["samples"]),
            "n_valid_pixels": int(s["valid_n"]),
            "n_changed_pixels": int(s["changed_n"]),
            "n_volume_labels": int(s["vol_n"]),
            "tau_h_m": self.tau_h_m,
        }


def compute_metrics(delta_h_pred_m: torch.Tensor, delta_h_true_m: torch.Tensor, valid: torch.Tensor,
                    volume_pred_m3: torch.Tensor, volume_true_m3: torch.Tensor, volume_valid: torch.Tensor,
                    *, tau_h_m: float) -> dict[str, float]:
    """The metrics of one batch (see the module docstring)."""
    acc = MetricAccumulator(tau_h_m=tau_h_m)
    acc.update(delta_h_pred_m, delta_h_true_m, valid, volume_pred_m3, volume_true_m3, volume_valid)
    return acc.compute()


def reference_baselines(split: Any, *, mean_volume_m3: float, batch_size: int = 4096) -> dict[str, float]:
    """Metrics of the model-free predictors on an open split (``open_split``), from its own tensors.

    Args:
        split: A resident or streaming split; its batches carry delta_h / s_H and V / s_V
            (``split.norm``).
        mean_volume_m3: The constant volume prediction, the train split's mean label
            (:func:`train_mean_volume_m3`) [m^3].
        batch_size: Samples per pass (does not change the pooled metrics).

    Returns:
        ``no_change_terrain_mae_m`` and ``no_change_changed_mae_m`` (predict delta_h = 0 everywhere;
        its changed-region IoU is 0 by definition), ``mean_volume_m3`` and ``mean_volume_mae_m3``
        (that constant as every scoop's prediction). NaN where there are no valid pixels or labels.
    """
    norm = split.norm
    acc = MetricAccumulator(tau_h_m=norm.tau_h_m)
    for batch in split.batches(np.arange(len(split)), batch_size=batch_size):
        true = batch.delta_h.float() * norm.s_h_m
        vol = batch.volume.float() * norm.s_v_m3
        acc.update(torch.zeros_like(true), true, batch.valid, torch.full_like(vol, mean_volume_m3), vol,
                   batch.volume_valid)
    m = acc.compute()
    return {"no_change_terrain_mae_m": m["terrain_mae_m"], "no_change_changed_mae_m": m["changed_mae_m"],
            "mean_volume_m3": float(mean_volume_m3), "mean_volume_mae_m3": m["volume_mae_m3"]}


def train_mean_volume_m3(store: Any) -> float:
    """Mean labelled loaded volume of a store's train split [m^3] (NaN without labels)."""
    train = store.split_indices("train")
    volumes = store.read("volume", train)[store.read("volume_valid", train).astype(bool)]
    return float(np.mean(volumes, dtype=np.float64)) if volumes.size else math.nan
