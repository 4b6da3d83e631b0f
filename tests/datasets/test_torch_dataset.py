"""Torch access to a store: normalization, NaN handling, channel subsets, balanced sampling, streaming."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wam.datasets.torch_dataset import (
    CHANNELS,
    INPUT_SETS,
    Normalization,
    ResidentSplit,
    SampleDataset,
    StreamingSplit,
    balanced_indices,
    channel_indices,
    normalize_inputs,
    open_split,
    shard_indices,
)
from wam.errors import InputError


def test_threaded_resident_load_equals_the_serial_one(tiny_store):
    serial = ResidentSplit(tiny_store, "train", block=3, workers=1)
    threaded = ResidentSplit(tiny_store, "train", block=3, workers=3)
    assert len(serial) > 3 * 4  # more blocks than the window, so the window slides
    for name in ("x", "delta_h", "valid", "volume", "volume_valid"):
        assert torch.equal(getattr(serial, name), getattr(threaded, name)), name


def test_inputs_are_normalized_with_store_stats_and_invalid_cells_are_zero(tiny_store):
    split = ResidentSplit(tiny_store, "train")
    norm = Normalization.from_store(tiny_store)
    idx = split.store_index
    height = tiny_store.read("height", idx)
    normals = tiny_store.read("normals", idx)
    dig = tiny_store.read("dig_depth", idx)
    valid = tiny_store.read("valid", idx).astype(bool)
    assert (~valid).any(), "the synthetic store should have invalid cells"
    assert np.isnan(height[~valid]).all()
    x = split.x.numpy()
    assert np.isfinite(x).all()
    assert (x[:, :, ~valid[0]][0] == 0).all()
    # A valid cell: (value - train mean) / train std, channel by channel.
    b, i, j = np.argwhere(valid)[len(np.argwhere(valid)) // 2]
    np.testing.assert_allclose(x[b, 0, i, j], (height[b, i, j] - norm.mean[0]) / norm.std[0], rtol=1e-5)
    np.testing.assert_allclose(x[b, 3, i, j], (normals[b, 2, i, j] - norm.mean[3]) / norm.std[3], rtol=1e-5)
    np.testing.assert_allclose(x[b, 5, i, j], (dig[b, i, j] - norm.mean[5]) / norm.std[5], rtol=1e-5)
    # Targets: delta_h / s_H (0 where invalid), V / s_V.
    dh = tiny_store.read("delta_h", idx)
    np.testing.assert_allclose(split.delta_h.numpy()[valid], dh[valid] / norm.s_h_m, rtol=1e-6)
    assert (split.delta_h.numpy()[~valid] == 0).all()
    np.testing.assert_allclose(split.volume.numpy(), tiny_store.read("volume", idx) / norm.s_v_m3, rtol=1e-6)
    assert norm.s_v_m3 == 6.0 and norm.tau_h_m == 0.05


@pytest.mark.parametrize("inputs", list(INPUT_SETS))
def test_channel_subsets_pick_the_named_channels(tiny_store, inputs):
    full = ResidentSplit(tiny_store, "val", inputs="H+N+A")
    sub = ResidentSplit(tiny_store, "val", inputs=inputs)
    chans = channel_indices(inputs)
    assert sub.in_channels == len(chans)
    assert sub.x.shape == (len(full), len(chans), 16, 16)
    torch.testing.assert_close(sub.x, full.x[:, list(chans)])
    names = [CHANNELS[c] for c in chans]
    assert names[0] == "height"
    assert ("sweep" in names) == ("A" in inputs)


def test_unknown_input_set_is_an_input_error():
    with pytest.raises(InputError, match="unknown input set"):
        channel_indices("H+X")


def test_any_roi_size(store_factory):
    store = store_factory("r25", roi_cells=25, episodes=6, per_episode=2)
    split = ResidentSplit(store, "train", inputs="H+A")
    batch = next(split.batches(np.arange(len(split)), batch_size=3))
    assert batch.x.shape == (3, 3, 25, 25) and batch.delta_h.shape == (3, 25, 25)
    assert batch.valid.dtype == torch.bool and batch.volume.shape == (3,)


def test_non_finite_value_on_a_valid_cell_names_the_source():
    norm = Normalization((0.0,) * 6, (1.0,) * 6, 1.0, 6.0, 0.05)
    h = np.zeros((2, 4, 4), np.float32)
    h[1, 2, 2] = np.nan
    valid = np.ones((2, 4, 4), np.uint8)
    args = (np.zeros((2, 3, 4, 4), np.float32), np.zeros((2, 4, 4), np.uint8),
            np.zeros((2, 4, 4), np.float32))
    with pytest.raises(InputError, match=r"mystore: non-finite height on a valid cell \(batch sample 1\)"):
        normalize_inputs(h, args[0], args[1], args[2], valid, norm=norm, source="mystore")
    valid[1, 2, 2] = 0  # the same NaN on an invalid cell is expected and becomes 0
    x = normalize_inputs(h, args[0], args[1], args[2], valid, norm=norm, source="mystore")
    assert x[1, 0, 2, 2] == 0 and np.isfinite(x).all()


def test_balanced_sampling_equalises_groups():
    rng = np.random.default_rng(0)
    groups = np.repeat([10, 20, 30, 40], [2, 8, 40, 150])  # very unequal episodes
    order = balanced_indices(groups, rng=rng)
    assert len(order) == len(groups)
    counts = np.bincount(np.searchsorted([10, 20, 30, 40], groups[order]), minlength=4)
    assert counts.max() - counts.min() <= 1  # each episode equally represented in the epoch
    # The large episode is subsampled without repeats; the small one cycles through all its members.
    big = order[groups[order] == 40]
    assert len(np.unique(big)) == len(big)
    small = order[groups[order] == 10]
    assert set(small.tolist()) == {0, 1}
    assert abs(np.sum(small == 0) - np.sum(small == 1)) <= 1
    # Epochs differ with the generator state, and the same seed repeats.
    assert not np.array_equal(order, balanced_indices(groups, rng=rng))
    np.testing.assert_array_equal(balanced_indices(groups, rng=np.random.default_rng(5)),
                                  balanced_indices(groups, rng=np.random.default_rng(5)))


def test_split_epoch_order_balances_store_episodes(store_factory):
    store = store_factory("unequal", episodes=3, sizes=[2, 4, 18], splits=["train"] * 3)
    split = ResidentSplit(store, "train")
    order = split.epoch_order(rng=np.random.default_rng(1))
    counts = np.bincount(split.groups[order])
    assert counts.max() - counts.min() <= 1 and counts.sum() == 24


def test_shards_are_disjoint_and_equal():
    order = np.random.default_rng(0).permutation(103)
    shards = [shard_indices(order, rank=r, world_size=4) for r in range(4)]
    assert {len(s) for s in shards} == {25}
    assert len(np.unique(np.concatenate(shards))) == 100


def test_streaming_matches_resident(tiny_store):
    resident = ResidentSplit(tiny_store, "train")
    stream = StreamingSplit(tiny_store, "train", window_chunks=1)
    stream.chunk = 5  # several windows even on a tiny store
    order = resident.epoch_order(rng=np.random.default_rng(3))
    seen = []
    for batch in stream.batches(order, batch_size=4, rng=np.random.default_rng(4)):
        ref = resident.gather(batch.index)
        torch.testing.assert_close(batch.x, ref.x)
        torch.testing.assert_close(batch.delta_h, ref.delta_h)
        assert torch.equal(batch.valid, ref.valid) and torch.equal(batch.volume_valid, ref.volume_valid)
        seen += batch.index.tolist()
    assert sorted(seen) == sorted(order.tolist())  # the same multiset of draws, regrouped by chunk


def test_open_split_modes_and_map_style_dataset(tiny_store):
    assert isinstance(open_split(tiny_store, "val", mode="auto"), ResidentSplit)
    assert isinstance(open_split(tiny_store, "val", mode="stream"), StreamingSplit)
    with pytest.raises(InputError):
        open_split(tiny_store, "val", mode="fast")
    ds = SampleDataset(tiny_store.path, "val", inputs="H+N")
    resident = ResidentSplit(tiny_store, "val", inputs="H+N")
    item = ds[2]
    assert int(item["index"]) == resident.store_index[2]
    torch.testing.assert_close(item["x"], resident.x[2])
    loader = torch.utils.data.DataLoader(ds, batch_size=4)
    assert next(iter(loader))["x"].shape == (4, 4, 16, 16)


def test_a_train_split_without_terrain_change_is_refused():
    from wam.datasets.torch_dataset import Normalization

    base = {"mean": [0.0] * 6, "std": [1.0] * 6, "s_V": 6.0, "tau_h_m": 0.02}
    assert Normalization.from_dict({**base, "s_H": 0.2}).s_h_m == 0.2
    with pytest.raises(ValueError, match="no terrain change"):
        Normalization.from_dict({**base, "s_H": 1e-9})
