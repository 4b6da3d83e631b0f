from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.plan.diffusion import (
    N_STRATA,
    ProposalData,
    ProposalModel,
    ProposalTrainConfig,
    downsample_height,
    stage_weights,
    strata,
    train_proposal,
)
from wam.plan.seeding import proposal_generator

CELLS = 30  # a coarse 2 m terrain grid keeps the CPU training short


def _pile(cy):
    xs = (np.arange(CELLS) + 0.5) * 60.0 / CELLS
    return 4.0 * np.exp(-((xs[:, None] - 30) ** 2 + (xs[None, :] - cy) ** 2) / 128.0)


def _synthetic(n=1200, seed=0):
    """Piles at random y; actions uniform on [-1, 1]^7 except the lateral offset, which follows the
    pile (so coverage and conditioning can both be checked); fill grows with the cutting depth."""
    rng = np.random.default_rng(seed)
    cy = rng.uniform(20.0, 40.0, n)
    h = np.stack([_pile(c) for c in cy])
    act = rng.uniform(-1.0, 1.0, (n, 7))
    act[:, 1] = np.clip((cy - 30.0) / 10.0 + rng.normal(0, 0.05, n), -1, 1)
    fill = np.clip(0.5 + 0.45 * act[:, 4] + rng.normal(0, 0.05, n), 0.0, 1.1)
    return ProposalData(h.astype(np.float16), act, rng.uniform(0.1, 1.0, n), fill, np.arange(n) // 40), cy


def test_downsample_and_strata():
    z = np.arange(300 * 300, dtype=np.float32).reshape(300, 300)
    d = downsample_height(z)
    assert d.shape == (60, 60)
    assert d[0, 0] == pytest.approx(z[:5, :5].mean())
    z[:5, :5] = np.nan
    z[5, 5] = np.nan
    d = downsample_height(z)
    assert np.isnan(d[0, 0]) and d[1, 1] == pytest.approx(np.nanmean(z[5:10, 5:10]))
    assert strata(np.array([0.0, 0.19, 0.2, 0.5, 0.79, 0.8, 1.3])).tolist() == [0, 0, 1, 2, 3, 4, 4]


def test_stage_weights_balance_episodes_and_strata():
    rng = np.random.default_rng(1)
    n = 600
    ep = np.repeat(np.arange(6), [200, 100, 100, 100, 50, 50])
    fill = np.clip(rng.normal(0.5, 0.12, n), 0, 1)  # mostly the middle stratum
    data = ProposalData(np.zeros((n, 4, 4), np.float16), np.zeros((n, 7)), np.ones(n), fill, ep)
    p, w = stage_weights(data, stage="coverage")
    assert p.sum() == pytest.approx(1.0)
    per_ep = np.bincount(ep, weights=p)
    np.testing.assert_allclose(per_ep, 1 / 6)  # episode-balanced
    s = strata(fill)
    mass = np.bincount(s, weights=p * w, minlength=N_STRATA)
    present = mass > 0
    np.testing.assert_allclose(mass[present], mass[present].mean())  # inverse-frequency: strata equal
    q, w2 = stage_weights(data, stage="finetune")
    np.testing.assert_array_equal(w2, 1.0)
    fine = np.bincount(s, weights=q, minlength=N_STRATA)
    nz = np.flatnonzero(present)
    assert np.all(np.diff(fine[nz]) > 0)  # higher strata sampled more often
    assert np.all(fine[nz] > 0)  # ... but every stratum kept
    with pytest.raises(ValueError):
        stage_weights(data, stage="other")


def test_short_training_covers_action_ranges_and_follows_condition(tmp_path):
    data, _ = _synthetic()
    model = train_proposal(
        data,
        train=ProposalTrainConfig(coverage_steps=200, finetune_steps=40, batch_size=64),
        device="cpu",
        progress=False,
    )
    hist = model.meta["history"]
    assert [h["stage"] for h in hist] == ["coverage", "finetune"]
    samples = {}
    for cy in (22.0, 38.0):
        h = _pile(cy)
        cond = model.condition(h, 0.5, 0.85)
        samples[cy] = np.vstack(
            [model.sample(cond, 16, generator=proposal_generator(3, 0, r)) for r in range(8)]
        )
    a = np.vstack(list(samples.values()))
    assert np.all(np.abs(a) <= 1.0)
    for j in (0, 2, 3, 5, 6):  # the free coordinates span most of [-1, 1]
        lo, hi = np.percentile(a[:, j], [5, 95])
        assert lo < -0.5 and hi > 0.5, (j, lo, hi)
    # The lateral offset follows the pile: left pile -> negative offsets, right pile -> positive.
    assert samples[38.0][:, 1].mean() - samples[22.0][:, 1].mean() > 0.3
    # Round trip through the checkpoint gives the same proposals.
    model.save(tmp_path / "run")
    again = ProposalModel.load(tmp_path / "run", device="cpu")
    h = _pile(30.0)
    g = proposal_generator(1, 2, 3)
    np.testing.assert_allclose(
        again.sample(again.condition(h, 0.5, 0.85), 16, generator=g),
        model.sample(model.condition(h, 0.5, 0.85), 16, generator=proposal_generator(1, 2, 3)),
        atol=1e-6,
    )


def test_bad_inputs_raise_input_error(tmp_path):
    with pytest.raises(InputError, match="not a proposal-model run"):
        ProposalModel.load(tmp_path)
    with pytest.raises(InputError, match="action"):
        ProposalData(np.zeros((3, 4, 4)), np.zeros((3, 6)), np.zeros(3), np.zeros(3), np.zeros(3))


def test_simulated_training_transitions(tmp_path):
    from wam.plan.proposal_data import load_transitions, save_transitions, simulate_training_data

    data = simulate_training_data(max_scoops=12, limit=2, workers=1, progress=False)
    assert len(data) == 24 and len(np.unique(data.episode)) == 2
    assert data.height_m.shape == (24, 60, 60) and np.isfinite(data.height_m.astype(np.float32)).all()
    assert np.all(np.abs(data.action) <= 1.0)
    assert np.all(np.diff(data.rho[:12]) <= 0) and data.rho[11] < data.rho[0]  # scoops remove material
    assert len(np.unique(strata(data.fill))) >= 3  # the behaviour visits several loaded-volume strata
    again = load_transitions(save_transitions(data, tmp_path / "t.npz"))
    np.testing.assert_array_equal(again.action, data.action)


def test_transitions_from_a_global60_store_and_roi_store_refused(tmp_path):
    from wam.datagen.minslope.generate import GenerateConfig, generate
    from wam.errors import StoreError
    from wam.schemas.store import SampleStore

    generate(tmp_path / "g60", GenerateConfig(episodes=3, roi="global60", max_scoops=4), progress=False)
    data = ProposalData.from_store(tmp_path / "g60")
    train = SampleStore.open(tmp_path / "g60").split_indices("train")
    assert len(train) > 0 and len(data) == len(train)  # the training split only
    assert data.height_m.shape == (len(train), 60, 60)
    assert np.all((data.rho > 0) & (data.rho <= 1.0)) and np.all(data.fill >= 0)
    assert data.height_m.astype(np.float32).max() > 1.0  # a pile, in metres
    generate(tmp_path / "r10", GenerateConfig(episodes=1, roi="roi10", max_scoops=2), progress=False)
    with pytest.raises(StoreError, match="Global-60"):
        ProposalData.from_store(tmp_path / "r10")
