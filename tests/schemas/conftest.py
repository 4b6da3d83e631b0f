"""Fixtures of small real stores for the schema tests."""

from __future__ import annotations

import pytest

from wam.schemas.synthetic import write_synthetic_store


@pytest.fixture
def store_path(tmp_path):
    """A committed store of six synthetic episodes of four samples, R = 16."""
    path = tmp_path / "good.zarr"
    write_synthetic_store(path)
    return path
