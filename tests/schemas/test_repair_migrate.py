"""``wam validate --repair`` re-derives what it can and says so; ``wam migrate`` updates older stores."""

from __future__ import annotations

import json
import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
from tests.schemas.test_corruption import CHUNK, CORRUPTIONS, R

from wam.errors import StoreError
from wam.schemas.repair import migrate_store, repair_store
from wam.schemas.stats import norm_close
from wam.schemas.store import SampleStore, StoreWriter, resplit
from wam.schemas.synthetic import synthetic_context, synthetic_episode, write_synthetic_store
from wam.schemas.validate import check_store, validate_store

# Written by wam with schema 1.0 and 2.0: 5 episodes of 3 samples, R = 8, chunks of 4, then resplit(seed=3).
OLD = {v: Path(__file__).parent / "data" / f"store-v{v}.tar.gz" for v in ("1.0", "2.0")}


@pytest.fixture
def store(tmp_path):
    path = tmp_path / "s.zarr"
    write_synthetic_store(path, n_episodes=6, n=4, roi_cells=R, chunk_samples=CHUNK)
    return path


REDERIVED = ["norm_stale", "norm_accumulator_stale", "norm_invalid", "consolidated_stale"]


@pytest.mark.parametrize("kind", REDERIVED)
def test_repair_rederives(store, kind):
    good = SampleStore.open(store).attrs["norm"]
    CORRUPTIONS[kind](store)
    assert kind in {v.kind for v in validate_store(store)}
    done = repair_store(store)
    assert done and all("\n" not in line for line in done)
    assert validate_store(store) == []
    assert SampleStore.open(store).attrs["norm"] == good  # the writer's bytes, not just close


def test_repair_drops_an_unreadable_chunk_past_the_commit_marker(store):
    # A killed writer's uncommitted chunk (samples 24-31), damaged: invisible to readers, dropped here.
    src = store / "height" / "c" / "2" / "0" / "0"
    past = store / "height" / "c" / "3" / "0" / "0"
    past.parent.mkdir(parents=True)
    past.write_bytes(src.read_bytes()[:-7] + b"garbage")
    done = repair_store(store)
    assert any("dropped 1 chunk file(s) past the commit marker" in line for line in done), done
    assert not past.exists() and validate_store(store) == []


def test_repair_leaves_what_it_cannot_rederive(store):
    CORRUPTIONS["chunk_corrupt"](store)  # a committed chunk: its samples are lost, not re-derived
    assert repair_store(store) == []
    assert "chunk_corrupt" in {v.kind for v in validate_store(store)}


def test_a_damaged_partial_chunk_stops_an_append_in_one_line(tmp_path):
    path = tmp_path / "p.zarr"
    write_synthetic_store(path, n_episodes=5, n=4, roi_cells=R, chunk_samples=CHUNK)  # 20: chunk 2 partial
    chunk = path / "volume" / "c" / "2"
    chunk.write_bytes(chunk.read_bytes()[:-1] + b"x")
    with pytest.raises(StoreError, match=r"'volume': chunk 2 \(samples 16-19\) cannot be read"):
        StoreWriter.resume(path)


def test_a_good_store_needs_no_repair(store):
    assert repair_store(store) == []


def test_a_lost_stats_file_is_reported_refused_by_the_writer_and_repaired(store):
    good = SampleStore.open(store).attrs["norm"]
    (store / "stats.json").unlink()
    [v] = validate_store(store)
    assert v.kind == "norm_accumulator_stale" and "stats.json" in v.message
    with pytest.raises(StoreError, match=r"stats\.json"):
        check_store(store)
    with pytest.raises(StoreError, match="--repair"), StoreWriter.resume(store) as w:
        w.append_episode(50, _episode(), context=synthetic_context(50))
    assert any("recomputed the norm" in line for line in repair_store(store))
    assert validate_store(store) == [] and SampleStore.open(store).attrs["norm"] == good


def _episode():
    return synthetic_episode(np.random.default_rng(50), 2, R, episode_id=50)


def _old(tmp_path, version) -> Path:
    with tarfile.open(OLD[version]) as tar:
        tar.extractall(tmp_path, filter="data")
    return tmp_path / f"v{version[0]}.zarr"


@pytest.mark.parametrize("version", sorted(OLD))
def test_old_store_names_what_to_run(tmp_path, version):
    path = _old(tmp_path, version)
    [v] = validate_store(path)
    assert v.kind == "schema_version_old" and f"schema_version {version}" in v.message
    assert "wam migrate STORE" in v.message
    with pytest.raises(StoreError, match="wam migrate"):
        SampleStore.open(path)
    with pytest.raises(StoreError, match="wam migrate"):
        check_store(path)


@pytest.mark.parametrize("version", sorted(OLD))
def test_migrate_equals_a_store_written_by_the_current_writer(tmp_path, version):
    path = _old(tmp_path, version)
    old = json.loads((path / "zarr.json").read_text())["attributes"]
    message = migrate_store(path)
    assert f"{version} -> 3.0" in message and validate_store(path) == []
    fresh = tmp_path / "fresh.zarr"
    write_synthetic_store(fresh, n_episodes=5, n=3, roi_cells=8, chunk_samples=4)
    resplit(fresh, seed=3)
    a, b = SampleStore.open(path), SampleStore.open(fresh)
    stats = ("norm", "norm_accumulator_digest")
    assert {k: v for k, v in a.attrs.items() if k not in stats} == {
        k: v for k, v in b.attrs.items() if k not in stats
    }
    assert a.attrs["split"] == old["split"]
    # resplit sums the train split block by block, the migration episode by episode: equal to rounding
    assert norm_close(a.attrs["norm"], b.attrs["norm"], rtol=1e-9) == []
    for name in a.load_all():
        assert np.array_equal(a.read(name), b.read(name), equal_nan=True), name
    assert migrate_store(path).endswith("nothing to migrate")


def test_migrated_store_resumes(tmp_path):
    path = _old(tmp_path, "2.0")
    migrate_store(path)
    with StoreWriter.resume(path) as w:
        assert w.n_episodes == 5
    shutil.rmtree(path)


def test_cli_repair_says_what_it_did_and_migrate_names_the_versions(store, tmp_path, capsys):
    from wam.cli.main import main

    CORRUPTIONS["norm_stale"](store)
    assert main(["validate", str(store)]) == 1
    capsys.readouterr()
    assert main(["validate", "--repair", str(store)]) == 0
    out = capsys.readouterr().out
    assert "repair: recomputed the norm from the" in out and ": valid (" in out
    old = _old(tmp_path, "1.0")
    assert main(["migrate", str(old)]) == 0
    assert "1.0 -> 3.0" in capsys.readouterr().out
    assert main(["validate", str(old)]) == 0
