"""Surface normals by finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from wam.geometry.normals import surface_normals


@pytest.mark.parametrize("theta", [0.0, 0.3, -0.6])
def test_tilted_plane_normals(theta):
    xs = (np.arange(20) + 0.5) * 0.2
    h = np.tan(theta) * xs[:, None] + np.zeros((1, 20))
    n = surface_normals(h, 0.2)
    assert n.shape == (3, 20, 20) and n.dtype == np.float32
    assert np.allclose(n[0], -np.sin(theta), atol=1e-6)
    assert np.allclose(n[1], 0.0, atol=1e-6)
    assert np.allclose(n[2], np.cos(theta), atol=1e-6)
    # Tilt along y the same way.
    ny = surface_normals(h.T, 0.2)
    assert np.allclose(ny[1], -np.sin(theta), atol=1e-6) and np.allclose(ny[0], 0.0, atol=1e-6)


def test_unit_length_and_nan_where_height_is_nan():
    rng = np.random.default_rng(3)
    h = rng.normal(size=(30, 30)).cumsum(axis=0) * 0.05
    h[10:13, 5:9] = np.nan
    n = surface_normals(h, 0.2)
    finite = np.isfinite(h)
    assert np.array_equal(np.isfinite(n).all(axis=0), finite)
    assert np.allclose(np.linalg.norm(n[:, finite], axis=0), 1.0, atol=1e-6)


def test_one_sided_next_to_invalid_cells_keeps_a_plane_exact():
    xs = (np.arange(12) + 0.5) * 0.2
    h = 0.4 * xs[:, None] + 0.1 * xs[None, :]
    h[6, :] = np.nan
    h[3, 3] = np.nan
    n = surface_normals(h, 0.2)
    norm = np.sqrt(1 + 0.4**2 + 0.1**2)
    ok = np.isfinite(h)
    assert np.allclose(n[0][ok], -0.4 / norm, atol=1e-6)
    assert np.allclose(n[1][ok], -0.1 / norm, atol=1e-6)


def test_batched_input():
    h = np.zeros((4, 8, 8))
    n = surface_normals(h, 0.2)
    assert n.shape == (4, 3, 8, 8) and np.allclose(n[:, 2], 1.0)
