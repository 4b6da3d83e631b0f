"""Fixtures shared by every test package (LeRobot style: one conftest at the root)."""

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
