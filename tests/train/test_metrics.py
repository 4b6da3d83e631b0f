"""Physical metrics on a crafted batch, checked against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from wam.datasets.torch_dataset import open_split
from wam.train.metrics import MetricAccumulator, compute_metrics, reference_baselines, train_mean_volume_m3

TAU = 0.05  # m


def crafted():
    # Sample 0 (2x2): true change [-0.2, 0.0 | 0.1, NaN(invalid)], predicted [-0.1, 0.06 | 0.0, 9.0].
    # Sample 1 (2x2): no change anywhere; predicted [0.0, 0.0 | 0.0, -0.08].
    true = torch.tensor([[[-0.2, 0.0], [0.1, float("nan")]], [[0.0, 0.0], [0.0, 0.0]]])
    pred = torch.tensor([[[-0.1, 0.06], [0.0, 9.0]], [[0.0, 0.0], [0.0, -0.08]]])
    valid = torch.tensor([[[1, 1], [1, 0]], [[1, 1], [1, 1]]], dtype=torch.bool)
    vol_true = torch.tensor([4.0, 0.0])
    vol_pred = torch.tensor([3.5, 1.0])
    return pred, true, valid, vol_pred, vol_true


def test_metrics_match_hand_computation():
    pred, true, valid, vp, vt = crafted()
    m = compute_metrics(pred, true, valid, vp, vt, torch.tensor([True, True]), tau_h_m=TAU)
    # Terrain MAE over the 7 valid pixels: |0.1| + |0.06| + |0.1| + 0 + 0 + 0 + |0.08| = 0.34.
    assert m["terrain_mae_m"] == pytest.approx(0.34 / 7)
    # True changed region T: (0,0,0) and (0,1,0). Errors there 0.1 and 0.1.
    assert m["changed_mae_m"] == pytest.approx(0.1)
    # Predicted region P: (0,0,0), (0,0,1) [0.06], (1,1,1) [0.08]; the invalid 9.0 does not count.
    # |P & T| = 1, |P | T| = 4.
    assert m["changed_iou"] == pytest.approx(0.25)
    assert m["volume_mae_m3"] == pytest.approx((0.5 + 1.0) / 2)
    assert m["volume_bias_m3"] == pytest.approx((-0.5 + 1.0) / 2)
    assert (m["n_samples"], m["n_valid_pixels"], m["n_changed_pixels"], m["n_volume_labels"]) == (2, 7, 2, 2)


def test_unlabelled_volumes_are_ignored_and_empty_regions_are_nan():
    pred, true, valid, vp, vt = crafted()
    m = compute_metrics(pred[1:], true[1:], valid[1:], vp[1:], vt[1:], torch.tensor([False]), tau_h_m=TAU)
    assert math.isnan(m["changed_mae_m"])  # nothing truly changed
    assert m["changed_iou"] == 0.0  # predicted change where there is none: union 1, intersection 0
    assert math.isnan(m["volume_mae_m3"]) and m["n_volume_labels"] == 0


def test_accumulation_pools_over_batches():
    pred, true, valid, vp, vt = crafted()
    r = torch.tensor([True, True])
    acc = MetricAccumulator(tau_h_m=TAU)
    acc.update(pred[:1], true[:1], valid[:1], vp[:1], vt[:1], r[:1])
    acc.update(pred[1:], true[1:], valid[1:], vp[1:], vt[1:], r[1:])
    assert acc.compute() == pytest.approx(compute_metrics(pred, true, valid, vp, vt, r, tau_h_m=TAU))


def test_reference_baselines_match_numpy(module_store):
    # Batches of 3 make the split span several batches, so the pooling across them is exercised too.
    split = open_split(module_store, "val", device="cpu")
    b = reference_baselines(split, mean_volume_m3=train_mean_volume_m3(module_store), batch_size=3)
    train, val = module_store.split_indices("train"), module_store.split_indices("val")
    labelled = module_store.read("volume_valid", train).astype(bool)
    mean_volume = module_store.read("volume", train)[labelled].astype(np.float64).mean()
    dh = module_store.read("delta_h", val).astype(np.float64)
    valid = module_store.read("valid", val).astype(bool)
    changed = valid & (np.abs(np.where(valid, dh, 0.0)) >= module_store.tau_h_m)
    v_ok = module_store.read("volume_valid", val).astype(bool)
    v = module_store.read("volume", val).astype(np.float64)[v_ok]
    assert b["mean_volume_m3"] == pytest.approx(mean_volume)
    assert b["no_change_terrain_mae_m"] == pytest.approx(np.abs(dh[valid]).mean())
    assert b["no_change_changed_mae_m"] == pytest.approx(np.abs(dh[changed]).mean())
    assert b["mean_volume_mae_m3"] == pytest.approx(np.abs(v - mean_volume).mean(), rel=1e-6)
    assert b["no_change_terrain_mae_m"] > 0
