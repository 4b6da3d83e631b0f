"""Writer and reader of the zarr sample store: round trip, chunks, xarray, resume, locking."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from wam.errors import InputError, StoreError
from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore, StoreWriter, resplit, sample_chunk_length
from wam.schemas.synthetic import synthetic_context, synthetic_episode, write_synthetic_store

R = 16


def episode(eid, *, n=4, roi_cells=R, seed=7):
    return synthetic_episode(np.random.default_rng([seed, eid]), n, roi_cells, episode_id=eid)


def write_store(path, **kw):
    write_synthetic_store(path, **kw)


def test_round_trip_arrays_attrs_and_episode_table(store_path):
    s = SampleStore.open(store_path)
    assert s.n == 24 and len(s) == 24 and s.n_episodes == 6
    assert s.domain == "synthetic" and s.roi_cells == R and s.bucket_capacity_m3 == 6.0
    for eid in range(6):
        ep = episode(eid)
        rows = slice(4 * eid, 4 * eid + 4)
        for name, value in ep.items():
            np.testing.assert_array_equal(s.read(name, rows), value.astype(ARRAYS[name].dtype), err_msg=name)
    split = s.read("split")
    t = s.episodes_table()
    np.testing.assert_array_equal(t["id"], np.arange(6))
    np.testing.assert_array_equal(t["first_sample"], np.arange(6) * 4)
    np.testing.assert_array_equal(t["n_samples"], np.full(6, 4))
    np.testing.assert_array_equal(np.repeat(t["split"], 4), split)
    assert list(t["geometry_id"]) == [f"pile-{e % 3}" for e in range(6)]
    np.testing.assert_array_equal(t["material.friction_deg"], 30.0 + np.arange(6))
    # Fancy reads return the requested order, the same values as slices.
    idx = [13, 2, 13, 0]
    np.testing.assert_array_equal(s.read("height", idx), s.read("height")[idx])
    for code in range(3):
        np.testing.assert_array_equal(s.split_indices(code), np.flatnonzero(split == code))
    for key in (
        "schema_version",
        "domain",
        "resolution_m",
        "roi_size_m",
        "roi_cells",
        "bucket_capacity_m3",
        "tau_h_m",
        "norm",
        "provenance",
        "committed",
    ):
        assert key in s.attrs
    assert s.attrs["roi_size_m"] == pytest.approx(R * 0.2)


@pytest.mark.parametrize(("roi_cells", "expected"), [(25, 512), (50, 128), (300, 4)])
def test_chunk_length_makes_height_chunks_about_one_megabyte(roi_cells, expected):
    L = sample_chunk_length(roi_cells)
    assert L == expected
    chunk_bytes = L * roi_cells * roi_cells * 4
    assert 2**20 <= chunk_bytes < 2**21


def test_all_arrays_share_the_sample_chunk_and_are_compressed(tmp_path):
    path = tmp_path / "s.zarr"
    write_store(path, n_episodes=2, roi_cells=25)
    meta = {name: json.loads((path / name / "zarr.json").read_text()) for name in ARRAYS}
    for name, m in meta.items():
        assert m["chunk_grid"]["configuration"]["chunk_shape"][0] == 512, name
        assert m["dimension_names"] == list(ARRAYS[name].dims)
        assert any(c["name"] == "blosc" and c["configuration"]["cname"] == "zstd" for c in m["codecs"]), name


def test_xarray_opens_with_named_dimensions(store_path):
    xr = pytest.importorskip("xarray")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "falling back from consolidated metadata" warning
        ds = xr.open_zarr(store_path)
    assert set(ds.data_vars) == set(ARRAYS)
    assert ds.sizes["sample"] == 24 and ds.sizes["x"] == R and ds.sizes["component"] == 3
    assert ds["normals"].dims == ("sample", "component", "x", "y")
    assert ds["action"].dims == ("sample", "action_dim")
    np.testing.assert_array_equal(ds["height"].values, SampleStore.open(store_path).read("height"))


def test_resume_appends_without_duplicates(tmp_path):
    path = tmp_path / "s.zarr"
    write_store(path, n_episodes=3)
    with StoreWriter(
        path,
        domain="synthetic",
        roi_cells=R,
        bucket_capacity_m3=6.0,
        tau_h_m=0.02,
        provenance={"generator": "wam.schemas.synthetic", "seed": 7},
    ) as w:
        assert w.committed_episodes == {0, 1, 2} and w.n_samples == 12
        with pytest.raises(StoreError, match="already committed"):
            w.append_episode(1, episode(1))
        for eid in range(6):
            if eid not in w.committed_episodes:
                w.append_episode(eid, episode(eid), context=synthetic_context(eid))
    ref = tmp_path / "ref.zarr"
    write_store(ref, n_episodes=6)
    a, b = SampleStore.open(path), SampleStore.open(ref)
    for name in ARRAYS:
        np.testing.assert_array_equal(a.read(name), b.read(name), err_msg=name)
    assert a.norm == b.norm


def test_resume_refuses_other_parameters(store_path):
    with pytest.raises(StoreError, match="roi_cells"):
        StoreWriter(
            store_path,
            domain="synthetic",
            roi_cells=R + 1,
            bucket_capacity_m3=6.0,
            tau_h_m=0.02,
            provenance={},
        )
    with pytest.raises(StoreError, match="seed"):
        StoreWriter(
            store_path,
            domain="synthetic",
            roi_cells=R,
            bucket_capacity_m3=6.0,
            tau_h_m=0.02,
            provenance={"seed": 8},
        )


def test_second_writer_is_refused_while_first_is_open(tmp_path):
    path = tmp_path / "s.zarr"
    kw = dict(domain="synthetic", roi_cells=R, bucket_capacity_m3=6.0, tau_h_m=0.02, provenance={})
    with StoreWriter(path, **kw):
        with pytest.raises(StoreError, match="another process is writing"):
            StoreWriter(path, **kw)
        with pytest.raises(StoreError, match="another process is writing"):
            resplit(path, seed=1)
    StoreWriter(path, **kw).close()  # free again once the first writer closed


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (lambda s: s.pop("volume"), "'volume' is missing"),
        (lambda s: s.update(height=s["height"][:, :-1]), "'height' has shape"),
        (lambda s: s.update(sweep=s["sweep"].astype(np.float32)), "'sweep' has dtype"),
        (lambda s: s["height"].__setitem__((0, R // 2, R // 2), np.nan), "height_not_finite"),
        (lambda s: s["dig_depth"].__setitem__((1, 0, 0), -0.5), "dig_depth_negative"),
        (lambda s: s["action"].__setitem__((0, 3), 1.5), "action_out_of_range"),
        (lambda s: s.update(bogus=np.zeros(4)), "unknown arrays"),
        (lambda s: s.update(episode=s["episode"] + 1), "ids other than"),
    ],
)
def test_bad_episode_is_refused_and_not_written(tmp_path, mutate, match):
    path = tmp_path / "s.zarr"
    write_store(path, n_episodes=1, context=False)
    with StoreWriter.resume(path) as w:
        ep = episode(1)
        mutate(ep)
        with pytest.raises(InputError, match=match) as err:
            w.append_episode(1, ep)
        assert "episode 1" in str(err.value) and str(path) in str(err.value)
    assert SampleStore.open(path).n == 4


def test_context_fields_must_match(tmp_path):
    path = tmp_path / "s.zarr"
    write_store(path, n_episodes=1)
    with StoreWriter.resume(path) as w, pytest.raises(InputError, match="context fields differ"):
        w.append_episode(1, episode(1), context={"geometry_id": "x"})


def test_open_missing_store_names_the_path(tmp_path):
    with pytest.raises(StoreError, match="no such store"):
        SampleStore.open(tmp_path / "nothing.zarr")


def test_resplit_is_group_disjoint_and_recomputes_norm(store_path):
    before = SampleStore.open(store_path).norm
    assignment = resplit(store_path, seed=5, fractions=(0.5, 0.25, 0.25))
    s = SampleStore.open(store_path)
    split, ep = s.read("split"), s.read("episode")
    for eid, code in assignment.items():
        assert set(split[ep == eid].tolist()) == {code}
    assert set(assignment.values()) == {0, 1, 2}
    assert s.norm["n_train_samples"] == int((split == 0).sum())
    assert s.norm != before or set(assignment.values()) == set()


def test_batched_append_writes_the_same_bytes_as_single_appends(tmp_path):
    single, batched = tmp_path / "single.zarr", tmp_path / "batched.zarr"
    write_store(single, n_episodes=5)
    kw = dict(
        domain="synthetic",
        roi_cells=R,
        bucket_capacity_m3=6.0,
        tau_h_m=0.02,
        provenance={"generator": "wam.schemas.synthetic", "seed": 7},
    )
    with StoreWriter(batched, **kw) as w:
        w.append_episodes(
            [0, 1, 2], [episode(e) for e in range(3)], contexts=[synthetic_context(e) for e in range(3)]
        )
        with pytest.raises(InputError, match="episode 4"):  # one bad episode: nothing of the batch is written
            bad = episode(4)
            bad["volume"][:] = -1.0
            w.append_episodes(
                [3, 4], [episode(3), bad], contexts=[synthetic_context(3), synthetic_context(4)]
            )
        assert w.n_episodes == 3
        w.append_episodes(
            [3, 4], [episode(3), episode(4)], contexts=[synthetic_context(3), synthetic_context(4)]
        )

    def files(p):
        return {
            str(f.relative_to(p)): f.read_bytes()
            for f in p.rglob("*")
            if f.is_file() and not f.name.startswith(".")
        }

    assert files(single) == files(batched)


def test_reorder_buffer_appends_in_episode_order_whatever_the_arrival_order(tmp_path):
    from wam.schemas.store import EpisodeReorderBuffer

    ref = tmp_path / "ref.zarr"
    write_store(ref, n_episodes=6, context=False)
    path = tmp_path / "s.zarr"
    kw = dict(
        domain="synthetic",
        roi_cells=R,
        bucket_capacity_m3=6.0,
        tau_h_m=0.02,
        provenance={"generator": "wam.schemas.synthetic", "seed": 7},
    )
    with StoreWriter(path, **kw) as w:
        w.append_episode(0, episode(0))  # a resumed run: episode 0 is already there
        buf = EpisodeReorderBuffer(w, range(6), batch=2)
        assert buf.pending == [1, 2, 3, 4, 5]
        committed = [buf.push(e, episode(e)) for e in (3, 1, 5, 2, 4)]  # as workers finish
        assert committed == [0, 0, 0, 3, 2] and w.n_episodes == 6  # 1, 2 and the held 3 go at once
        with pytest.raises(StoreError, match="not expected"):
            buf.push(3, episode(3))
    a, b = SampleStore.open(path), SampleStore.open(ref)
    for name in ARRAYS:
        np.testing.assert_array_equal(a.read(name), b.read(name), err_msg=name)
    assert a.norm == b.norm


def test_a_skipped_episode_does_not_hold_back_the_ones_after_it(tmp_path):
    from wam.schemas.store import EpisodeReorderBuffer

    kw = dict(domain="synthetic", roi_cells=R, bucket_capacity_m3=6.0, tau_h_m=0.02,
              provenance={"generator": "wam.schemas.synthetic", "seed": 7})
    ref, path = tmp_path / "ref.zarr", tmp_path / "s.zarr"
    with StoreWriter(ref, **kw) as w:
        for e in (0, 2, 3):
            w.append_episode(e, episode(e))
    with StoreWriter(path, **kw) as w:
        buf = EpisodeReorderBuffer(w, range(4))
        assert [buf.push(3, episode(3)), buf.push(0, episode(0))] == [0, 1]
        assert buf.skip(1) == 0 and w.n_episodes == 1  # 2 is not in yet: 3 still waits
        assert buf.push(2, episode(2)) == 2 and buf.pending == []
        with pytest.raises(StoreError, match="not expected"):
            buf.skip(1)
    a, b = SampleStore.open(path), SampleStore.open(ref)
    for name in ARRAYS:
        np.testing.assert_array_equal(a.read(name), b.read(name), err_msg=name)


def test_a_refused_resume_names_the_config_settings_that_differ(tmp_path):
    path = tmp_path / "s.zarr"
    config = {"profile": {"heightmap": {"surface": "top", "resolution_m": 0.2}, "radius": 0.18}, "scoops": 4}
    kw = dict(domain="synthetic", roi_cells=R, bucket_capacity_m3=6.0, tau_h_m=0.02)
    with StoreWriter(path, provenance={"config": config}, **kw):
        pass
    changed = {"profile": {"heightmap": {"surface": "bank_volume", "resolution_m": 0.2}, "radius": 0.18},
               "scoops": 5}
    expected = (r"cannot resume: provenance config differs from the store's \("
                r"config.profile.heightmap.surface: 'top' in the store, 'bank_volume' requested; "
                r"config.scoops: 4 in the store, 5 requested\)$")
    with pytest.raises(StoreError, match=expected):
        StoreWriter(path, provenance={"config": changed}, **kw)
    # Six settings differ: four are named, then a count.
    many = {"profile": {"heightmap": {"surface": "bank_volume", "resolution_m": 0.1}, "radius": 0.2},
            "scoops": 5, "seed": 1, "format": "gpu-csv"}
    six = r"config.profile.radius: 0.18 in the store, 0.2 requested; and 2 more\)$"
    with pytest.raises(StoreError, match=six):
        StoreWriter(path, provenance={"config": many}, **kw)


def _files(p):
    return {
        str(f.relative_to(p)): f.read_bytes()
        for f in p.rglob("*")
        if f.is_file() and not f.name.startswith(".")
    }


def _writer_kw(**extra):
    return dict(
        domain="synthetic",
        roi_cells=R,
        bucket_capacity_m3=6.0,
        tau_h_m=0.02,
        provenance={"generator": "wam.schemas.synthetic", "seed": 7},
        **extra,
    )


def test_episodes_prepared_elsewhere_write_the_same_bytes_and_are_held_to_the_store(tmp_path):
    from wam.schemas.store import prepare_episode

    raw, prepared = tmp_path / "raw.zarr", tmp_path / "prepared.zarr"
    write_store(raw, n_episodes=5)  # splits by the hash: train and other episodes both appear
    with StoreWriter(prepared, **_writer_kw()) as w:
        ready = [prepare_episode(episode(e), e, roi_cells=R, bucket_capacity_m3=6.0) for e in range(5)]
        with pytest.raises(InputError, match="prepared as episode 0"):
            w.append_episode(1, ready[0], context=synthetic_context(1))
        other_r = prepare_episode(episode(0, roi_cells=8), 0, roi_cells=8, bucket_capacity_m3=6.0)
        other_c = prepare_episode(episode(0), 0, roi_cells=R, bucket_capacity_m3=5.0)
        for wrong in (other_r, other_c):
            with pytest.raises(InputError, match="prepared for R = "):
                w.append_episode(0, wrong, context=synthetic_context(0))
        assert w.n_episodes == 0
        w.append_episodes([0, 1], ready[:2], contexts=[synthetic_context(e) for e in (0, 1)])
        for e in (2, 3, 4):
            w.append_episode(e, ready[e], context=synthetic_context(e))
    assert _files(raw) == _files(prepared)
    assert SampleStore.open(prepared).norm["n_train_samples"] > 0


def test_a_bad_episode_is_refused_where_it_is_prepared():
    from wam.schemas.store import prepare_episode

    bad = episode(2)
    bad["volume"][1] = -1.0
    with pytest.raises(InputError, match=r"^worker 1: episode 2: .*volume"):
        prepare_episode(bad, 2, roi_cells=R, bucket_capacity_m3=6.0, where="worker 1: episode 2")


def test_commit_every_buffers_episodes_until_the_batch_is_full(tmp_path):
    path = tmp_path / "buffered.zarr"
    with StoreWriter(path, **_writer_kw(commit_every=3)) as w:
        for eid in range(2):
            w.append_episode(eid, episode(eid), context=synthetic_context(eid))
        assert w.pending_episodes == [0, 1] and w.n_episodes == 0
        assert SampleStore.open(path).n == 0  # waiting episodes are not visible
        with pytest.raises(StoreError, match="waiting"):
            w.append_episode(1, episode(1), context=synthetic_context(1))
        w.append_episode(2, episode(2), context=synthetic_context(2))  # the third: commits the batch
        assert w.pending_episodes == [] and SampleStore.open(path).n_episodes == 3
        for eid in range(3, 5):
            w.append_episode(eid, episode(eid), context=synthetic_context(eid))
        assert SampleStore.open(path).n_episodes == 3
    assert SampleStore.open(path).n_episodes == 5  # close commits the rest
    reference = tmp_path / "single.zarr"
    write_store(reference, n_episodes=5)
    assert _files(path) == _files(reference)  # batching does not change a byte


def test_commit_interval_commits_an_episode_that_waited_long_enough(tmp_path):
    path = tmp_path / "timed.zarr"
    with StoreWriter(path, **_writer_kw(commit_every=100, commit_interval_s=0.0)) as w:
        w.append_episode(0, episode(0), context=synthetic_context(0))
        assert SampleStore.open(path).n_episodes == 1


def test_bad_commit_options_are_refused(tmp_path):
    with pytest.raises(InputError, match="commit_every"):
        StoreWriter(tmp_path / "a.zarr", **_writer_kw(commit_every=0))


def test_append_never_reads_a_chunk_back(tmp_path, monkeypatch):
    """The partial last chunk is rewritten from the writer's memory: appending reads no chunk, at any size."""
    from wam.schemas.atomic_store import AtomicLocalStore

    reads: list[str] = []
    real_get = AtomicLocalStore.get

    async def counting_get(self, key, *args, **kwargs):
        reads.append(key)
        return await real_get(self, key, *args, **kwargs)

    path = tmp_path / "s.zarr"
    # 8-sample chunks and 3-sample episodes: appends land mid-chunk and across chunk boundaries.
    with StoreWriter(path, **_writer_kw(chunk_samples=8)) as w:
        w.append_episode(0, episode(0, n=3), context=synthetic_context(0))
        monkeypatch.setattr(AtomicLocalStore, "get", counting_get)
        for eid in range(1, 9):
            w.append_episode(eid, episode(eid, n=3), context=synthetic_context(eid))
        monkeypatch.undo()
        raw = json.loads((path / "height" / "zarr.json").read_text())["shape"][0]
        assert raw == 32 and SampleStore.open(path).n == 27  # grown a chunk at a time, 27 committed
    assert [k for k in reads if "/c/" in k] == []
    assert json.loads((path / "height" / "zarr.json").read_text())["shape"][0] == 27  # trimmed at close
    s = SampleStore.open(path)
    want = np.concatenate([episode(e, n=3)["height"] for e in range(9)])
    np.testing.assert_array_equal(s.read("height"), want)
    np.testing.assert_array_equal(s.episodes_table()["first_sample"], np.arange(9) * 3)


def test_xarray_reads_a_checksummed_store_with_cf_flags(tmp_path):
    import xarray as xr

    path = tmp_path / "x.zarr"
    write_synthetic_store(path)
    ds = xr.open_zarr(path)
    s = SampleStore.open(path)
    assert ds.sizes["sample"] == s.n
    assert np.array_equal(ds["height"].values, s.read("height"), equal_nan=True)
    assert list(ds["split"].attrs["flag_values"]) == [0, 1, 2]
    assert ds["split"].attrs["flag_meanings"] == "train val test"
    assert ds["volume"].attrs["units"] == "m^3" and ds["volume"].attrs["long_name"]
