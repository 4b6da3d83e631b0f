"""Normalization statistics: train split only, mergeable accumulators equal to a direct computation."""

from __future__ import annotations

import numpy as np
import pytest

from wam.schemas.digest import sample_digests
from wam.schemas.stats import CHANNELS, NORM_INPUTS, LogHistogram, NormAccumulator, compute_norm
from wam.schemas.synthetic import synthetic_episode

NAMES = NORM_INPUTS


def _episodes(k=6, n=5, r=16):
    eps = [synthetic_episode(np.random.default_rng([2, e]), n, r, episode_id=e) for e in range(k)]
    for ep in eps:
        ep["digest"] = sample_digests(ep)
    return eps


def _stack(eps):
    return {k: np.concatenate([e[k] for e in eps]) for k in eps[0]}


def test_histogram_percentile_within_half_a_percent():
    rng = np.random.default_rng(0)
    for values in (
        rng.lognormal(-2, 1.5, 200_000),
        np.abs(rng.normal(0, 0.3, 50_001)),
        rng.uniform(0, 5, 999),
    ):
        h = LogHistogram()
        for part in np.array_split(values, 7):
            h.add(part)
        for q in (50, 99):
            exact = np.percentile(values, q)
            assert abs(h.percentile(q) - exact) / exact < 0.005


def test_merged_accumulators_equal_direct_statistics_over_valid_train_cells():
    eps = _episodes()
    train = [0, 2, 3]
    acc = NormAccumulator()
    for e in train:
        acc.add(**{k: eps[e][k] for k in NAMES})
    norm = acc.norm(bucket_capacity_m3=6.0, tau_h_m=0.02)
    a = _stack([eps[e] for e in train])
    on = a["valid"] == 1
    channels = (
        a["height"],
        a["normals"][:, 0],
        a["normals"][:, 1],
        a["normals"][:, 2],
        a["sweep"],
        a["dig_depth"],
    )
    for c, x in enumerate(channels):
        v = x[on].astype(np.float64)
        assert norm["mean"][c] == pytest.approx(v.mean(), rel=1e-9, abs=1e-12), CHANNELS[c]
        assert norm["std"][c] == pytest.approx(v.std(), rel=1e-9), CHANNELS[c]
    exact_sh = np.percentile(np.abs(a["delta_h"][on]), 99)
    assert abs(norm["s_H"] - exact_sh) / exact_sh < 0.005
    assert norm["s_V"] == 6.0 and norm["s_V_source"] == "capacity"
    assert norm["n_train_samples"] == 15 and norm["channels"] == list(CHANNELS)
    # Serialised and restored accumulators give the same statistics.
    assert NormAccumulator.from_dict(acc.to_dict()).norm(bucket_capacity_m3=6.0, tau_h_m=0.02) == norm


def test_only_the_train_split_counts():
    eps = _episodes()
    a = _stack(eps)
    n = a["height"].shape[0]
    train = np.repeat([True, False, True, False, False, True], 5)
    norm, _ = compute_norm(
        lambda k, s, e: a[k][s:e], n, train, bucket_capacity_m3=None, tau_h_m=0.02, block=4
    )
    # Change only the non-train samples wildly: the statistics must not move.
    b = {k: v.copy() for k, v in a.items()}
    b["height"][~train] += 100.0
    b["delta_h"][~train] *= 50.0
    b["volume"][~train] = 8.0
    norm_b, _ = compute_norm(
        lambda k, s, e: b[k][s:e], n, train, bucket_capacity_m3=None, tau_h_m=0.02, block=7
    )
    assert norm_b["mean"] == pytest.approx(norm["mean"]) and norm_b["s_H"] == pytest.approx(norm["s_H"])
    assert norm_b["s_V"] == pytest.approx(norm["s_V"])
    # Without a capacity, s_V is the p99 of the labelled train volumes.
    vols = a["volume"][train & (a["volume_valid"] == 1)]
    assert norm["s_V_source"] == "p99"
    assert abs(norm["s_V"] - np.percentile(vols, 99)) / np.percentile(vols, 99) < 0.005


def test_empty_train_split_gives_no_statistics():
    norm = NormAccumulator().norm(bucket_capacity_m3=None, tau_h_m=0.02)
    assert norm["mean"] == [None] * 6 and norm["s_H"] is None and norm["s_V"] is None
