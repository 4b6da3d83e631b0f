"""``validate_store`` accepts a good store and rejects each kind of corruption, naming the samples."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import zarr

import wam.schemas.validate as validate_module
from wam.schemas.store import SampleStore
from wam.schemas.store.attributes import decode_attrs, encode_attrs
from wam.schemas.synthetic import write_synthetic_store
from wam.schemas.validate import validate_store

R = 16


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    path = tmp_path_factory.mktemp("validate") / "template.zarr"
    write_synthetic_store(path, n_episodes=6, n=4, roi_cells=R)
    return path


@pytest.fixture
def store(template, tmp_path):
    path = tmp_path / "s.zarr"
    shutil.copytree(template, path)
    return path


def _array(path, name):
    return zarr.open_array(store=zarr.storage.LocalStore(path), path=name, mode="r+")


def _edit_root(path, edit):
    """Edit the root attributes as wam reads them (nested), stored back flat."""
    meta = json.loads((path / "zarr.json").read_text())
    attrs = decode_attrs(meta["attributes"])
    edit(attrs)
    meta["attributes"] = encode_attrs(attrs)
    (path / "zarr.json").write_text(json.dumps(meta))


def _replace_array(path, name, data):
    """Recreate array ``name`` with other data (dtype or shape), as a buggy converter might."""
    old = _array(path, name)
    dims = old.metadata.dimension_names
    shutil.rmtree(path / name)
    arr = zarr.create_array(
        store=zarr.storage.LocalStore(path),
        name=name,
        shape=data.shape,
        dtype=data.dtype,
        chunks=data.shape,
        dimension_names=dims,
    )
    arr[...] = data


def kinds(path):
    return {v.kind for v in validate_store(path)}


def _valid_cell(path, sample):
    valid = SampleStore.open(path).read("valid", sample)
    i, j = np.argwhere(valid == 1)[len(np.argwhere(valid == 1)) // 2]
    return int(i), int(j)


def test_good_store_is_valid(store):
    assert validate_store(store) == []


def test_nan_height_on_valid_cell(store):
    i, j = _valid_cell(store, 13)
    _array(store, "height")[13, i, j] = np.nan
    [v] = [v for v in validate_store(store) if v.kind == "height_not_finite"]
    assert v.samples == [13] and v.count == 1


def test_mask_value_two(store):
    _array(store, "valid")[5, 0, 0] = 2
    assert "valid_not_binary" in kinds(store)


def test_negative_dig_depth(store):
    _array(store, "dig_depth")[7, 3, 3] = -0.1
    assert "dig_depth_negative" in kinds(store)


def test_dig_depth_outside_sweep(store):
    sweep = SampleStore.open(store).read("sweep", 2)
    i, j = np.argwhere(sweep == 0)[0]
    _array(store, "dig_depth")[2, int(i), int(j)] = 0.3
    found = [v for v in validate_store(store) if v.kind == "dig_depth_outside_sweep"]
    assert found and found[0].samples == [2]


def test_non_unit_normal(store):
    i, j = _valid_cell(store, 9)
    arr = _array(store, "normals")
    arr[9, :, i, j] = np.asarray(arr[9, :, i, j]) * 1.1
    assert "normals_not_unit" in kinds(store)


def test_volume_above_one_and_a_half_capacity(store):
    _array(store, "volume")[3] = 1.5 * 6.0 + 0.5
    _array(store, "volume_valid")[3] = 1
    assert "volume_above_capacity" in kinds(store)


def test_volume_without_label(store):
    _array(store, "volume_valid")[4] = 0
    _array(store, "volume")[4] = 1.0
    assert "volume_without_label" in kinds(store)


def test_action_out_of_range(store):
    _array(store, "action")[6, 2] = 1.7
    assert "action_out_of_range" in kinds(store)


def test_partly_nan_action(store):
    _array(store, "action")[6, 2] = np.nan
    assert "action_out_of_range" in kinds(store)


def test_wrong_dtype(store):
    _replace_array(store, "sweep", SampleStore.open(store).read("sweep").astype(np.float32))
    assert "array_wrong_dtype" in kinds(store)


def test_wrong_shape(store):
    _replace_array(store, "height", np.zeros((24, R, R + 1), dtype=np.float32))
    assert "array_wrong_shape" in kinds(store)


def test_missing_array(store):
    shutil.rmtree(store / "volume")
    assert "array_missing" in kinds(store)


def test_missing_array_metadata(store):
    (store / "height" / "zarr.json").unlink()
    assert "array_metadata_invalid" in kinds(store)


def test_corrupt_root_zarr_json(store):
    (store / "zarr.json").write_text('{"zarr_format": 3, "node_ty')
    assert kinds(store) == {"zarr_json_invalid"}


def test_split_leakage_across_a_group(store):
    split = _array(store, "split")
    split[1] = (int(split[0]) + 1) % 3  # sample 1 is in episode 0 with samples 0, 2, 3
    found = {v.kind: v for v in validate_store(store)}
    assert "split_leakage" in found and 1 in found["split_leakage"].samples


def test_stale_norm(store):
    def edit(attrs):
        attrs["norm"]["mean"][0] += 0.05

    _edit_root(store, edit)
    assert kinds(store) == {"norm_stale"}


def test_norm_not_from_train_split(store):
    # Norm over every sample instead of the train split: the classic leakage bug.
    from wam.schemas.stats import compute_norm

    s = SampleStore.open(store)
    norm, _ = compute_norm(
        lambda k, a, b: s.read(k, slice(a, b)), s.n, np.ones(s.n, bool), bucket_capacity_m3=6.0, tau_h_m=0.02
    )
    _edit_root(store, lambda attrs: attrs.update(norm=norm))
    assert "norm_stale" in kinds(store)


def test_committed_count_beyond_arrays(store):
    _edit_root(store, lambda a: a["committed"].update(n_samples=a["committed"]["n_samples"] + 4))
    assert {"committed_inconsistent", "episodes_table_invalid"} <= kinds(store)


def test_episode_table_disagrees(store):
    _array(store, "episodes/first_sample")[2] = 9
    assert "episodes_table_invalid" in kinds(store)


def test_unknown_schema_version(store):
    _edit_root(store, lambda a: a.update(schema_version="0.1"))
    assert kinds(store) == {"schema_version_unknown"}


def test_missing_attribute(store):
    _edit_root(store, lambda a: a.pop("provenance"))
    assert "attrs_missing" in kinds(store)


def test_reads_block_by_block_and_reports_global_indices(tmp_path, monkeypatch):
    store = tmp_path / "chunked.zarr"
    write_synthetic_store(store, n_episodes=6, n=4, roi_cells=R, chunk_samples=3)
    assert SampleStore.open(store).chunk_samples == 3
    monkeypatch.setattr(validate_module, "_BLOCK_BYTES", 1)  # one 3-sample chunk per block: 8 blocks
    assert validate_store(store) == []  # norm accumulated over blocks equals the writer's per episode
    for s in (10, 22):
        i, j = _valid_cell(store, s)
        _array(store, "delta_h")[s, i, j] = np.inf
    [v] = [v for v in validate_store(store) if v.kind == "delta_h_not_finite"]
    assert v.samples == [10, 22] and v.count == 2


def test_an_implausible_terrain_change_is_reported(store):
    # An MPM map once read -965 m where particles had fallen through the ground plane.
    i, j = _valid_cell(store, 3)
    _array(store, "delta_h")[3, i, j] = -965.0
    [v] = [v for v in validate_store(store) if v.kind == "delta_h_implausible"]
    assert v.samples == [3] and "10 m" in v.message
