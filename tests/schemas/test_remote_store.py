"""Stores at fsspec URLs: a committed store published to one reads back the same; damage is named."""

from __future__ import annotations

import sys
import uuid

import numpy as np
import pytest

from wam.errors import InputError, StoreError
from wam.schemas.sample import ARRAYS
from wam.schemas.store import SampleStore, StoreWriter, publish_store
from wam.schemas.synthetic import write_synthetic_store

fsspec = pytest.importorskip("fsspec")


@pytest.fixture
def url():
    root = f"/wam-test-{uuid.uuid4().hex}"
    yield f"memory://{root}/s.zarr"
    fs = fsspec.filesystem("memory")
    if fs.exists(root):
        fs.rm(root, recursive=True)


def _same(a: SampleStore, b: SampleStore) -> None:
    assert (a.n, a.n_episodes, a.norm, a.provenance) == (b.n, b.n_episodes, b.norm, b.provenance)
    for name in ARRAYS:
        np.testing.assert_array_equal(a.read(name), b.read(name), err_msg=name)
    for name, column in a.episodes_table().items():
        np.testing.assert_array_equal(column, b.episodes_table()[name], err_msg=name)


def test_a_published_store_reads_back_the_same_and_grows_with_its_source(tmp_path, url):
    local = tmp_path / "s.zarr"
    write_synthetic_store(local, n_episodes=3)
    assert publish_store(local, url) > 10
    _same(SampleStore.open(local), SampleStore.open(url))
    write_synthetic_store(local, n_episodes=5)  # the local store grows; published again over the old copy
    publish_store(local, url)
    remote = SampleStore.open(url)
    assert remote.n_episodes == 5
    _same(SampleStore.open(local), remote)
    # A file:// URL reads the local directory through the same path.
    _same(SampleStore.open(local), SampleStore.open(local.resolve().as_uri()))


def test_a_missing_remote_chunk_or_store_is_named(tmp_path, url):
    local = tmp_path / "s.zarr"
    write_synthetic_store(local, n_episodes=2)
    publish_store(local, url)
    fsspec.filesystem("memory").rm(url.removeprefix("memory://") + "/height/c/0/0/0")
    store = SampleStore.open(url)
    with pytest.raises(StoreError, match=r"s\.zarr: array 'height': chunk 0 .* is missing"):
        store.read("height")
    assert store.read("volume").shape == (store.n,)  # the other arrays still read
    with pytest.raises(StoreError, match=r"zarr\.json is missing"):
        SampleStore.open(url.replace("s.zarr", "none.zarr"))


def test_a_store_with_a_running_writer_is_not_published(tmp_path, url):
    local = tmp_path / "s.zarr"
    write_synthetic_store(local, n_episodes=1)
    with StoreWriter.resume(local), pytest.raises(StoreError, match="writer"):
        publish_store(local, url)
    assert not fsspec.filesystem("memory").exists(url.removeprefix("memory://") + "/zarr.json")


def test_the_command_line_writes_a_url_through_a_stage_and_checks_a_url(tmp_path, url, monkeypatch, capsys):
    from wam.cli.main import main
    from wam.schemas.store.remote import stage_path

    monkeypatch.setenv("WAM_STAGE_DIR", str(tmp_path / "stage"))
    args = ["generate", "minslope", "--out", url, "--episodes", "3", "--max-scoops", "3", "--seed", "2", "-q"]
    assert main(args) == 0
    stage = stage_path(url)
    assert stage.is_relative_to(tmp_path / "stage") and stage.parts[-1] == "s.zarr"
    _same(SampleStore.open(stage), SampleStore.open(url))
    assert main(["validate", url]) == 0
    assert f"{url}: valid (9 samples, 3 episodes" in capsys.readouterr().out
    assert main(["validate", "--repair", url]) == 1
    assert "--repair needs a local store" in capsys.readouterr().err
    # A chunk lost at the URL: the check before training names the URL and the chunk.
    fs = fsspec.filesystem("memory")
    root = url.split("://", 1)[1]
    fs.rm(next(k for k in fs.find(f"{root}/height") if "/c/" in k))
    assert main(["train", "--data", url, "--out", str(tmp_path / "run"), "--device", "cpu", "-q"]) == 1
    err = capsys.readouterr().err
    assert f"error: {url}: " in err and "height" in err, err
    assert main(["generate", "minslope", "--out", "nosuchscheme://b/x.zarr", "--episodes", "1", "-q"]) == 1
    assert "nosuchscheme://b/x.zarr" in capsys.readouterr().err
    assert not (tmp_path / "stage" / "nosuchscheme").exists()


def test_an_s3_url_without_s3fs_says_which_extra_installs_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "s3fs", None)  # an import of s3fs now fails, as where it is absent
    # and fsspec forgets a class an earlier test loaded
    monkeypatch.delitem(sys.modules["fsspec.registry"]._registry, "s3", raising=False)
    with pytest.raises(InputError, match=r"s3://bucket/s\.zarr: .*pip install 'wam\[remote\]'"):
        SampleStore.open("s3://bucket/s.zarr")
