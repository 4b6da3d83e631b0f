"""Consumers refuse bad stores: ``check_store`` (before train, evaluate, plan train-proposal) in one line."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import pytest
from tests.schemas.test_corruption import CHUNK, CORRUPTIONS, R, _attrs

from wam.errors import StoreError
from wam.schemas.store import SampleStore
from wam.schemas.synthetic import write_synthetic_store
from wam.schemas.validate import check_store


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    path = tmp_path_factory.mktemp("check") / "template.zarr"
    write_synthetic_store(path, n_episodes=6, n=4, roi_cells=R, chunk_samples=CHUNK)
    return path


@pytest.fixture
def store(template, tmp_path):
    path = tmp_path / "s.zarr"
    shutil.copytree(template, path)
    return path


def test_good_store_passes(store):
    check_store(store)
    check_store(store, domain="synthetic")


# What `wam train` used to train on without complaint, and what only the attributes show.
REFUSED = [
    "split_leakage",
    "duplicate_across_splits",
    "norm_stale",
    "array_wrong_dtype",
    "consolidated_mismatch",
    "volume_negative",
    "array_metadata_invalid",
    "chunk_missing",
    "norm_invalid",
    "resplit_interrupted",
    "committed_invalid",
    "schema_version_old",
]


@pytest.mark.parametrize("kind", REFUSED)
def test_refuses_in_one_line(store, kind):
    CORRUPTIONS[kind](store)
    with pytest.raises(StoreError) as err:
        check_store(store)
    assert "\n" not in str(err.value) and str(err.value).count(str(store)) == 1, str(err.value)


def test_refuses_a_norm_from_another_store(store, tmp_path):
    other = tmp_path / "other.zarr"
    write_synthetic_store(other, n_episodes=6, n=4, roi_cells=R, chunk_samples=CHUNK, seed=8)
    attrs = SampleStore.open(other).attrs
    shutil.copy(other / "stats.json", store / "stats.json")
    digest = attrs["norm_accumulator_digest"]
    _attrs(store, lambda a: a.update(norm=attrs["norm"], norm_accumulator_digest=digest))
    with pytest.raises(StoreError, match="train split"):
        check_store(store)


def test_refuses_a_changed_bucket_capacity(store):
    _attrs(store, lambda a: a.update(bucket_capacity_m3=9.0))
    with pytest.raises(StoreError, match="bucket_capacity_m3"):
        check_store(store)


def test_refuses_another_domain(store):
    with pytest.raises(StoreError, match="needs a 'minslope' store"):
        check_store(store, domain="minslope")


def test_is_cheap(tmp_path):
    path = tmp_path / "big.zarr"
    write_synthetic_store(path, n_episodes=40, n=8, roi_cells=50)
    t0 = time.perf_counter()
    check_store(path)
    assert time.perf_counter() - t0 < 2.0


def test_train_refuses_a_bad_store_in_one_line(store, tmp_path):
    CORRUPTIONS["norm_stale"](store)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "wam.cli.main", "train", "--data", str(store), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "norm_stale" in lines[0], proc.stderr
    assert not out.exists()
