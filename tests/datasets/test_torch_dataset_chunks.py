"""SampleDataset's chunk-aligned reading: the chunk-ordered sampler and DataLoader batches."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from wam.datasets.torch_dataset import ChunkBatchSampler, ResidentSplit, SampleDataset


@pytest.fixture(scope="module")
def chunked_store(tmp_path_factory):
    """A real store of 8 episodes x 9 samples in chunks of 8 samples (so episodes straddle chunks)."""
    from wam.schemas.store import SampleStore, StoreWriter
    from wam.schemas.synthetic import synthetic_episode

    path = tmp_path_factory.mktemp("chunks") / "store"
    rng = np.random.default_rng(7)
    cycle = ["train", "train", "val", "train", "test", "train", "train", "val"]
    with StoreWriter(path, domain="synthetic", roi_cells=12, bucket_capacity_m3=6.0, tau_h_m=0.05,
                     provenance={"generator": "tests"}, chunk_samples=8) as writer:
        for e, split in enumerate(cycle):
            writer.append_episode(e, synthetic_episode(rng, 9, 12, episode_id=e), split=split)
    return SampleStore.open(path)


def _chunks_of_batch(chunk_of, batch):
    return set(chunk_of[np.asarray(batch)].tolist())


@pytest.mark.parametrize("streams", [1, 2, 3])
def test_an_epoch_covers_each_position_once_and_streams_own_disjoint_chunks(streams):
    # Positions of a split: gaps where other splits' rows sit, chunks of 8 samples.
    chunk_of = np.repeat(np.arange(0, 20, 2), [8, 3, 8, 5, 8, 8, 1, 8, 8, 7])
    sampler = ChunkBatchSampler(chunk_of, batch_size=5, seed=3, window_chunks=2, streams=streams)
    batches = list(sampler)
    assert len(batches) == len(sampler)
    flat = np.concatenate(batches)
    assert sorted(flat.tolist()) == list(range(len(chunk_of)))
    # A DataLoader with `streams` workers hands batch b to worker b % streams: no chunk is read by two.
    # (Checked over the complete rounds, before the shortest stream ends.)
    rounds = min(len(x) for x in sampler._stream_batches())
    owned = [set() for _ in range(streams)]
    for b, batch in enumerate(batches[: streams * rounds]):
        owned[b % streams] |= _chunks_of_batch(chunk_of, batch)
    for a in range(streams):
        for b in range(a + 1, streams):
            assert not owned[a] & owned[b]
    # Each batch draws from one window of at most 2 chunks (plus the next window at a stream's seam).
    assert max(len(_chunks_of_batch(chunk_of, b)) for b in batches) <= 4


def test_the_shuffle_is_seeded_and_changes_with_the_epoch():
    chunk_of = np.repeat(np.arange(12), 16)
    a = ChunkBatchSampler(chunk_of, batch_size=8, seed=1)
    b = ChunkBatchSampler(chunk_of, batch_size=8, seed=1)
    first = [list(x) for x in a]
    assert first == [list(x) for x in b]
    a.set_epoch(1)
    assert [list(x) for x in a] != first
    unshuffled = list(ChunkBatchSampler(chunk_of, batch_size=8, shuffle=False))
    assert np.concatenate(unshuffled).tolist() == list(range(len(chunk_of)))
    dropped = list(ChunkBatchSampler(np.repeat(np.arange(3), 7), batch_size=4, drop_last=True))
    assert all(len(x) == 4 for x in dropped)


def test_items_and_batches_equal_the_resident_split(chunked_store):
    ds = SampleDataset(chunked_store.path, "train", cache_chunks=2)
    resident = ResidentSplit(chunked_store, "train")
    assert len(np.unique(ds.chunk_of)) > 3 and ds.chunk_samples == 8
    pos = np.array([0, len(ds) - 1, 9, 3, 17, 9])
    batch = ds[pos]
    torch.testing.assert_close(batch["x"], resident.x[pos])
    torch.testing.assert_close(batch["delta_h"], resident.delta_h[pos])
    assert torch.equal(batch["valid"], resident.valid[pos])
    torch.testing.assert_close(batch["volume"], resident.volume[pos])
    assert batch["index"].tolist() == resident.store_index[pos].tolist()
    item = ds[-1]
    torch.testing.assert_close(item["x"], resident.x[-1])
    with pytest.raises(IndexError):
        ds[len(ds)]
    # A plain DataLoader (random order, per-item fetch through __getitems__) gives the same samples.
    plain = next(iter(torch.utils.data.DataLoader(ds, batch_size=7, shuffle=False)))
    torch.testing.assert_close(plain["x"], resident.x[:7])


def test_a_chunk_ordered_epoch_decodes_each_chunk_once(chunked_store, monkeypatch):
    # The loader raises the cache to a window plus one (3 chunks): fewer than the split's chunks.
    ds = SampleDataset(chunked_store.path, "train", cache_chunks=1)
    assert len(set(ds.chunk_of.tolist())) > 4
    decoded = []
    real = SampleDataset._decoded

    def counting(self, chunk):
        if chunk not in self._cache:
            decoded.append(chunk)
        return real(self, chunk)

    monkeypatch.setattr(SampleDataset, "_decoded", counting)
    seen = []
    for batch in ds.loader(batch_size=4, num_workers=0, window_chunks=2, seed=5):
        seen += batch["index"].tolist()
    assert sorted(seen) == ds.store_index.tolist()
    assert sorted(decoded) == sorted(set(ds.chunk_of.tolist()))


def test_two_forked_workers_deliver_the_split_once(chunked_store):
    ds = SampleDataset(chunked_store.path, "train")
    ds[0]  # the parent has the store open and a chunk cached before the workers fork
    resident = ResidentSplit(chunked_store, "train")
    loader = ds.loader(batch_size=5, num_workers=2, seed=2, timeout=120)
    pos_of = {int(s): k for k, s in enumerate(resident.store_index)}
    seen = []
    for batch in loader:
        pos = [pos_of[int(s)] for s in batch["index"]]
        torch.testing.assert_close(batch["x"], resident.x[pos])
        seen += pos
    assert sorted(seen) == list(range(len(resident)))


def test_bench_data_prints_samples_per_second(chunked_store, capsys):
    from wam.cli.main import main

    assert main(["bench", "data", str(chunked_store.path), "--batch-size", "4", "--workers", "0",
                 "--seconds", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "load average" in out and "samples/s" in out
