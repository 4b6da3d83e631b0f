"""Points and particles to height maps."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.grid import GridSpec
from wam.geometry.raster import (
    point_counts,
    rasterize_mass,
    rasterize_points_max,
    rasterize_points_mean,
    rasterize_top_surface,
)

SPEC = GridSpec(20, 15, x0_m=1.0, y0_m=-2.0, resolution_m=0.2)


def _pile(rng, n=20000):
    x = rng.uniform(1.0, 5.0, n)
    y = rng.uniform(-2.0, 1.0, n)
    z = rng.uniform(0.0, 1.0, n) * np.exp(-((x - 3) ** 2 + y**2))
    return np.c_[x, y, z]


def test_mass_rasteriser_conserves_volume_exactly(rng):
    pts = _pile(rng)
    vol = rng.uniform(1e-5, 3e-5, len(pts))
    phi = 0.6
    g = rasterize_mass(pts, SPEC, particle_volume_m3=vol, packing_fraction=phi, empty_is_ground=True)
    assert np.isfinite(g.z).all()
    total = g.z.sum() * SPEC.resolution_m**2
    assert total == pytest.approx(vol.sum() / phi, rel=1e-12)
    # The same through masses and bulk density: h = sum(m) / (rho_bulk A).
    rho_s = 2650.0
    g2 = rasterize_mass(pts, SPEC, masses_kg=vol * rho_s, bulk_density_kg_m3=phi * rho_s,
                        empty_is_ground=True)
    assert np.allclose(g2.z, g.z, rtol=1e-12, atol=0)


def test_mass_footprint_conserves_volume_and_moves_smoothly(rng):
    # Each particle's volume is shared by the overlap of its plan square with the cells: the total of
    # the particles whose centres lie on the grid is kept exactly (a square over the edge is moved back
    # inside), a lattice of cubes aligned with the cells reads its true height, and a particle sliding
    # by a tenth of a cell moves a tenth of its volume (binning by the centre moves all of it, or none).
    s = 0.2
    inner = np.c_[rng.uniform(1.0, 5.0, 5000), rng.uniform(-2.0, 1.0, 5000), rng.uniform(0, 1, 5000)]
    for side in (0.2, 0.3, 0.45):
        g = rasterize_mass(inner, SPEC, particle_volume_m3=s**3, packing_fraction=1.0, footprint_m=side,
                           empty_is_ground=True)
        assert g.z.sum() * SPEC.resolution_m**2 == pytest.approx(len(inner) * s**3, rel=1e-12)
    outside = np.vstack([inner, [[0.99, 0.0, 0.1], [3.0, 1.01, 0.1]]])  # centres off the grid: left out
    g = rasterize_mass(outside, SPEC, particle_volume_m3=s**3, packing_fraction=1.0, footprint_m=s,
                       empty_is_ground=True)
    assert g.z.sum() * SPEC.resolution_m**2 == pytest.approx(len(inner) * s**3, rel=1e-12)
    edge = rasterize_mass(np.array([[1.05, 0.1, 0.1]]), SPEC, particle_volume_m3=s**3, packing_fraction=1.0,
                          footprint_m=s, empty_is_ground=True)
    assert edge.z[0, 10] == pytest.approx(s)  # its square is moved to lie on the first column
    cols = (np.arange(5) + 0.5) * s + 2.0
    layers = (np.arange(3) + 0.5) * s
    lattice = np.stack(np.meshgrid(cols, cols - 2.0, layers, indexing="ij"), -1).reshape(-1, 3)
    g = rasterize_mass(lattice, SPEC, particle_volume_m3=s**3, packing_fraction=1.0, footprint_m=s,
                       empty_is_ground=True)
    assert np.allclose(g.z[5:10, 10:15], 3 * s) and g.z.sum() * 0.04 == pytest.approx(75 * s**3)
    one = np.array([[2.1, 0.1, 0.1]])  # the centre of cell (5, 10)
    moved = one + np.array([0.02, 0.0, 0.0])
    h0, h1 = (rasterize_mass(p, SPEC, particle_volume_m3=s**3, packing_fraction=1.0, footprint_m=s,
                             empty_is_ground=True).z for p in (one, moved))
    assert h0[5, 10] == pytest.approx(s) and h1[5, 10] == pytest.approx(0.9 * s)
    assert h1[6, 10] == pytest.approx(0.1 * s)


def test_points_outside_are_dropped_and_sparse_cells_are_nan(rng):
    pts = np.array([[1.05, -1.95, 0.3], [1.1, -1.9, 0.5], [1.5, -1.5, 0.2], [100.0, 0.0, 1.0]])
    g = rasterize_mass(pts, SPEC, particle_volume_m3=0.004, packing_fraction=0.5, min_points=2)
    assert g.z[0, 0] == pytest.approx(2 * 0.004 / 0.5 / 0.04)
    assert np.isnan(g.z[2, 2])  # one point, fewer than min_points
    assert np.isnan(g.z).sum() == g.z.size - 1  # empty cells are NaN, never zero
    counts = point_counts(pts, SPEC)
    assert counts.sum() == 3 and counts[0, 0] == 2


def test_top_surface_and_mass_height_differ_by_the_packing_fraction():
    # A simple cubic lattice of spheres (radius r, spacing 2r) has packing fraction pi/6, so three
    # layers stand 6r tall: the top surface is exactly that, and so is the mass height with phi = pi/6.
    # Assuming a typical bulk packing of 0.6 instead (physics.md) gives (pi/6)/0.6 of it.
    r = 0.025
    spec = GridSpec(4, 4, resolution_m=0.2)
    g = (np.arange(16) + 0.5) * 2 * r
    zs = r + 2 * r * np.arange(3)
    pts = np.stack(np.meshgrid(g, g, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    vol = 4.0 / 3.0 * np.pi * r**3
    top = rasterize_top_surface(pts, r, spec)
    assert np.allclose(top.z, 6 * r)
    exact = rasterize_mass(pts, spec, particle_volume_m3=vol, packing_fraction=np.pi / 6)
    assert np.allclose(exact.z, 6 * r)
    loose = rasterize_mass(pts, spec, particle_volume_m3=vol, packing_fraction=0.6)
    assert np.allclose(loose.z / top.z, (np.pi / 6) / 0.6)
    # An overhang (a lone particle high above a cell) lifts the top surface but hardly the mass.
    lifted = np.vstack([pts, [[0.1, 0.1, 1.0]]])
    assert rasterize_top_surface(lifted, r, spec).z[0, 0] == pytest.approx(1.0 + r)
    assert rasterize_mass(lifted, spec, particle_volume_m3=vol, packing_fraction=np.pi / 6).z[0, 0] == (
        pytest.approx(6 * r + vol / (np.pi / 6) / 0.04))


def test_top_surface_of_particles_coarser_than_the_cells_has_no_pits():
    # An MPM lattice of 0.4 m particles (r = 0.2 m, cubes of 0.4 m) on 0.2 m cells: three cells in four
    # hold no particle centre, yet every cell under the block must read the block's top, and a cell
    # beyond the block's edge must stay empty ground.
    r, spec = 0.2, GridSpec(10, 10, resolution_m=0.2)
    g = 0.2 + 0.4 * np.arange(4)  # centres over x, y in [0, 1.6]
    zs = r + 2 * r * np.arange(3)  # three layers: top at 1.2 m
    pts = np.stack(np.meshgrid(g, g, zs, indexing="ij"), axis=-1).reshape(-1, 3)
    top = rasterize_top_surface(pts, r, spec, empty_is_ground=True)
    assert np.allclose(top.z[:8, :8], 1.2)
    assert np.all(top.z[8:, :] == 0.0) and np.all(top.z[:, 8:] == 0.0)
    # Small particles (r < half a cell) still only mark their own cell.
    lone = rasterize_top_surface(np.array([[0.31, 0.31, 0.5]]), 0.05, spec, empty_is_ground=True)
    assert lone.z[1, 1] == pytest.approx(0.55) and np.count_nonzero(lone.z) == 1


def test_lidar_max_and_mean():
    pts = np.array([[1.1, -1.9, 0.2], [1.15, -1.85, 0.6], [1.3, -1.9, 0.1]])
    mx = rasterize_points_max(pts, SPEC)
    mean = rasterize_points_mean(pts, SPEC)
    assert mx.z[0, 0] == pytest.approx(0.6) and mean.z[0, 0] == pytest.approx(0.4)
    assert mean.z[1, 0] == pytest.approx(0.1)
    assert np.isnan(mean.z[5, 5])
    grounded = rasterize_points_mean(pts, SPEC, empty_is_ground=True)
    assert grounded.z[5, 5] == 0.0


def test_bad_input_is_one_clear_error():
    with pytest.raises(InputError, match="packing_fraction"):
        rasterize_mass(np.zeros((3, 3)), SPEC, particle_volume_m3=1e-4, packing_fraction=1.5)
    with pytest.raises(InputError, match="either particle_volume_m3"):
        rasterize_mass(np.zeros((3, 3)), SPEC)
    with pytest.raises(InputError, match="not finite"):
        rasterize_top_surface(np.array([[np.nan, 0, 0]]), 0.01, SPEC)
    with pytest.raises(InputError, match="radii"):
        rasterize_top_surface(np.zeros((3, 3)), np.ones(2), SPEC)


def test_lidar_mean_is_the_bincount_mean_of_the_points_on_the_grid():
    rng = np.random.default_rng(4)
    spec = GridSpec.covering(-3.0, 3.0, -2.0, 2.0, resolution_m=0.2)
    pts = np.c_[rng.uniform(-4.0, 4.0, (20_000, 2)), rng.normal(1.0, 0.5, 20_000)]  # some off the grid
    i = np.floor((pts[:, 0] - spec.x0_m) / spec.resolution_m).astype(np.int64)
    j = np.floor((pts[:, 1] - spec.y0_m) / spec.resolution_m).astype(np.int64)
    on = (i >= 0) & (i < spec.nx) & (j >= 0) & (j < spec.ny)
    flat = i[on] * spec.ny + j[on]
    total = np.bincount(flat, weights=pts[on, 2], minlength=spec.nx * spec.ny)
    counts = np.bincount(flat, minlength=spec.nx * spec.ny)
    want = np.where(counts >= 3, total / np.maximum(counts, 1), np.nan).reshape(spec.shape)
    np.testing.assert_array_equal(rasterize_points_mean(pts, spec, min_points=3).z, want)
    with pytest.raises(InputError, match="1 points are not finite"):
        rasterize_points_mean(np.vstack([pts, [[0.0, np.nan, 1.0]]]), spec)
    with pytest.raises(InputError, match=r"shape \(P, 3\)"):
        rasterize_points_mean(pts[:, :2], spec)
