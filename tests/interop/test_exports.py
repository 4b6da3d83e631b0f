"""Store exports: HDF5 and Hugging Face folders round-trip to stores with identical arrays."""

from __future__ import annotations

import json

import numpy as np
import pytest

from wam.errors import InputError
from wam.interop import export_hdf5, export_hf, import_hdf5, import_hf, push_hf
from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore
from wam.schemas.synthetic import write_synthetic_store


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> SampleStore:
    path = tmp_path_factory.mktemp("src") / "store"
    write_synthetic_store(path, n_episodes=6, n=3, roi_cells=12, seed=3)
    return SampleStore.open(path)


def assert_same_store(a: SampleStore, b: SampleStore) -> None:
    assert (a.n, a.n_episodes, a.roi_cells, a.domain) == (b.n, b.n_episodes, b.roi_cells, b.domain)
    for name in ARRAYS:
        x, y = a.read(name), b.read(name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)  # NaN == NaN here
    ta, tb = a.episodes_table(), b.episodes_table()
    assert list(ta) == list(tb)
    for key in ta:
        assert [str(v) for v in ta[key]] == [str(v) for v in tb[key]], key
    assert a.split_summary() == b.split_summary()
    assert a.norm == b.norm


def test_hdf5_round_trip_is_identical_and_plain_h5py_reads_it(source, tmp_path):
    import h5py

    path = export_hdf5(source, tmp_path / "scoops.h5")
    with h5py.File(path, "r") as f:
        assert f["height"].shape == (source.n, 12, 12)
        assert f["delta_h"].attrs["units"] == "m"
        assert list(f["normals"].attrs["dimension_names"]) == ["sample", "component", "x", "y"]
        assert f.attrs["domain"] == "synthetic"
        assert json.loads(f.attrs["provenance"])["seed"] == 3
        assert f["split"].attrs["flag_meanings"] == "train val test"
        assert f["valid"].attrs["flag_values"].dtype == np.uint8 and f["sweep"].attrs["long_name"]
        assert f["roi_pose"].attrs["column_units"] == "m m rad"
        np.testing.assert_array_equal(f["volume"][()], source.read("volume"))
        assert [v.decode() for v in f["episodes/geometry_id"][()]] == list(
            map(str, source.episodes_table()["geometry_id"]))
    assert_same_store(source, import_hdf5(path, tmp_path / "back"))
    with pytest.raises(InputError, match="already exists"):
        import_hdf5(path, tmp_path / "back")


def test_hdf5_import_rejects_a_foreign_file(tmp_path):
    import h5py

    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = np.zeros(3)
    with pytest.raises(InputError, match="not a wam HDF5 export"):
        import_hdf5(tmp_path / "other.h5", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_hf_folder_round_trip_card_and_datasets_load(source, tmp_path):
    pytest.importorskip("pyarrow")
    out = export_hf(source, tmp_path / "hf", licence="cc-by-4.0", shard_bytes=4000)
    shards = sorted(p.name for p in (out / "data").glob("*.parquet"))
    train = source.split_indices("train").size
    assert sum(n.startswith("train-") for n in shards) > 1  # small shards: several per split
    card = (out / "README.md").read_text()
    assert card.startswith("---\nlicense: cc-by-4.0\n")
    for text in ("| delta_h | float32 | x=12 x y=12 | m |", f"| train | {train} |", "## Provenance",
                 "wam.schemas.synthetic", "s_H"):
        assert text in card
    assert_same_store(source, import_hf(out, tmp_path / "back"))

    datasets = pytest.importorskip("datasets")
    ds = datasets.load_dataset(str(out), split="train", cache_dir=str(tmp_path / "cache"))
    assert len(ds) == train
    row = ds.with_format("numpy")[1]
    i = int(row["sample_index"])
    assert i == source.split_indices("train")[1]
    np.testing.assert_array_equal(np.asarray(row["height"], np.float32), source.read("height", i))
    np.testing.assert_array_equal(np.asarray(row["normals"], np.float32), source.read("normals", i))
    episodes = datasets.load_dataset(str(out), "episodes", split="train", cache_dir=str(tmp_path / "cache"))
    assert len(episodes) == source.n_episodes


def test_hf_import_of_a_truncated_folder_fails_cleanly(source, tmp_path):
    pytest.importorskip("pyarrow")
    out = export_hf(source, tmp_path / "hf")
    next((out / "data").glob("val-*.parquet")).unlink()
    with pytest.raises(InputError, match="parquet shards hold"):
        import_hf(out, tmp_path / "back")
    assert not (tmp_path / "back").exists()


def test_push_without_a_token_is_a_clear_error(source, tmp_path, monkeypatch):
    monkeypatch.delenv("HF_TOKEN", raising=False)
    monkeypatch.setenv("HF_HOME", str(tmp_path / "hf-home"))
    monkeypatch.setenv("HF_TOKEN_PATH", str(tmp_path / "hf-home" / "token"))
    with pytest.raises(InputError, match="no Hugging Face token"):
        push_hf(tmp_path, "someone/scoops")


def test_cli_export_then_import_both_formats(source, tmp_path, capsys):
    pytest.importorskip("pyarrow")
    from wam.cli.main import main

    for fmt, out in (("hdf5", tmp_path / "s.h5"), ("hf", tmp_path / "hf")):
        assert main(["export", str(source.path), "--format", fmt, "--out", str(out)]) == 0
        assert f"{out}: {len(source)} samples" in capsys.readouterr().out
        assert main(["import", fmt, str(out), "--out", str(tmp_path / f"back-{fmt}")]) == 0
        assert capsys.readouterr().out == (f"{tmp_path / f'back-{fmt}'}: {len(source)} samples, "
                                           f"{source.n_episodes} episodes ({source.domain})\n")
        assert_same_store(source, SampleStore.open(tmp_path / f"back-{fmt}"))
    assert main(["import", "hf", str(tmp_path / "s.h5"), "--out", str(tmp_path / "x")]) == 1
    assert "not a wam Hugging Face export" in capsys.readouterr().err
    assert main(["export", str(source.path), "--format", "onnx", "--out", str(tmp_path / "o")]) == 1
    assert "a store has no 'onnx' export (formats: hdf5, hf)" in capsys.readouterr().err
    assert main(["export", str(source.path), "--format", "hdf5", "--out", str(tmp_path / "s.h5")]) == 1
    assert "s.h5" in capsys.readouterr().err  # an existing output is kept unless --overwrite
