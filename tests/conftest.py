"""Fixtures shared by every test package (LeRobot style: one conftest at the root).

Tiny real sample stores (``tiny_store``, ``store_factory``, ``module_store``) are written with the
real ``StoreWriter`` from ``wam.schemas.synthetic`` episodes.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

# Headless plotting and a known Warp kernel cache, before any test imports matplotlib or warp.
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("WARP_CACHE_PATH", os.path.expanduser("~/.cache/wam/warp"))


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator: tests are deterministic."""
    return np.random.default_rng(1234)


def write_tiny_store(path, *, episodes: int = 6, per_episode: int = 6, roi_cells: int = 16, seed: int = 0,
                     sizes: list[int] | None = None, splits: list[str] | None = None):
    """A real store of synthetic episodes; splits cycle train x4, val, test unless given."""
    from wam.schemas.store import SampleStore, StoreWriter
    from wam.schemas.synthetic import synthetic_episode

    rng = np.random.default_rng(seed)
    cycle = ["train", "train", "train", "train", "val", "test"]
    with StoreWriter(path, domain="synthetic", roi_cells=roi_cells, bucket_capacity_m3=6.0, tau_h_m=0.05,
                     provenance={"generator": "tests", "seed": seed}) as writer:
        for e in range(episodes):
            n = sizes[e] if sizes else per_episode
            split = splits[e] if splits else cycle[e % len(cycle)]
            writer.append_episode(e, synthetic_episode(rng, n, roi_cells, episode_id=e), split=split)
    return SampleStore.open(path)


@pytest.fixture
def tiny_store(tmp_path):
    """A tiny real store (6 episodes x 6 samples at R = 16, splits train x4, val, test)."""
    return write_tiny_store(tmp_path / "store")


@pytest.fixture
def store_factory(tmp_path):
    """``store_factory(name, **options)``: a fresh tiny store under tmp_path (see write_tiny_store)."""
    return lambda name="store", **kw: write_tiny_store(tmp_path / name, **kw)


@pytest.fixture(scope="module")
def module_store(tmp_path_factory):
    """One tiny store shared by the tests of a module (for fixtures that train once per module)."""
    return write_tiny_store(tmp_path_factory.mktemp("module") / "store")
