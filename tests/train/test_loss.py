"""The paper's loss on crafted batches: five-fold weight of changed pixels, masks, denominators."""

from __future__ import annotations

import math

import pytest
import torch

from wam.train.loss import pixel_weights, terrain_loss, volume_loss, world_model_loss

TAU_N = 0.1  # tau_H / s_H


def crafted():
    # One 2x2 sample: a changed pixel (|0.5| >= 0.1), two unchanged valid ones, one invalid (NaN).
    target = torch.tensor([[[0.5, 0.02], [-0.05, float("nan")]]])
    valid = torch.tensor([[[1, 1], [1, 0]]], dtype=torch.bool)
    pred = torch.tensor([[[0.3, 0.12], [0.05, 7.0]]])
    return pred, target, valid


def test_changed_pixels_weigh_five_times():
    _, target, valid = crafted()
    w = pixel_weights(target, valid, tau_n=TAU_N)
    assert w.tolist() == [[[5.0, 1.0], [1.0, 0.0]]]
    # The boundary belongs to the changed region: |dh| >= tau.
    assert pixel_weights(torch.tensor([0.1, -0.1, 0.0999]), torch.ones(3, dtype=torch.bool),
                         tau_n=0.1).tolist() == [5.0, 5.0, 1.0]


def test_terrain_loss_value_and_gradient_ratio():
    pred, target, valid = crafted()
    pred.requires_grad_(True)
    loss = terrain_loss(pred, target, valid, tau_n=TAU_N)
    # (5 * 0.2 + 1 * 0.1 + 1 * 0.1) / (5 + 1 + 1); the invalid NaN pixel contributes nothing.
    assert loss.item() == pytest.approx((5 * 0.2 + 0.1 + 0.1) / 7, rel=1e-6)
    loss.backward()
    g = pred.grad[0]
    assert torch.isfinite(g).all() and g[1, 1] == 0
    assert abs(g[0, 0].item()) == pytest.approx(5 * abs(g[0, 1].item()), rel=1e-6)
    assert abs(g[0, 1].item()) == pytest.approx(1 / 7, rel=1e-6)


def test_empty_masks_give_zero_not_nan():
    pred = torch.ones(2, 3, 3, requires_grad=True)
    target = torch.full((2, 3, 3), float("nan"))
    valid = torch.zeros(2, 3, 3, dtype=torch.bool)
    assert terrain_loss(pred, target, valid, tau_n=TAU_N).item() == 0.0
    no_labels = torch.zeros(2, dtype=torch.bool)
    assert volume_loss(torch.ones(2), torch.full((2,), float("nan")), no_labels).item() == 0


def test_volume_loss_is_smooth_l1_over_labelled_samples():
    pred = torch.tensor([0.2, 3.0, 0.9, 5.0])
    target = torch.tensor([0.7, 0.5, 0.9, float("nan")])
    r = torch.tensor([1, 1, 1, 0], dtype=torch.bool)
    # SL1(beta 1): 0.5 e^2 for |e| < 1, |e| - 0.5 otherwise.
    expected = (0.5 * 0.5**2 + (2.5 - 0.5) + 0.0) / 3
    assert volume_loss(pred, target, r).item() == pytest.approx(expected, rel=1e-6)


def test_joint_loss_adds_terms_with_lambda_one_and_auxiliary():
    pred, target, valid = crafted()
    vp, vt, r = torch.tensor([1.5]), torch.tensor([0.5]), torch.tensor([True])
    parts = world_model_loss(pred, vp, target, vt, valid, r, tau_n=TAU_N)
    assert parts.total.item() == pytest.approx(parts.terrain.item() + 0.5, rel=1e-6)
    aux = torch.tensor(0.25)
    with_aux = world_model_loss(pred, vp, target, vt, valid, r, tau_n=TAU_N, auxiliary=aux)
    assert with_aux.total.item() == pytest.approx(parts.total.item() + 0.25, rel=1e-6)
    assert math.isfinite(with_aux.total.item())
