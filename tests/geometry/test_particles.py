"""Loaded volume from particles inside the bucket, and the bank-volume map that shares its measure."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import HeightGrid
from wam.geometry.particles import bank_volume_map, loaded_mask, loaded_volume_m3
from wam.geometry.raster import rasterize_top_surface


def _lattice(b: Bucket, spacing: float) -> np.ndarray:
    # Site cells aligned with the lip (x = 0), the side plates (y = +-W/2) and the floor (z = t), so
    # the flat walls cut no cell in half and the count is unbiased there.
    g = -spacing / 2 - spacing * np.arange(round(2.0 / spacing))
    gy = np.arange(-0.5 * b.width_m - 0.2, 0.5 * b.width_m + 0.2, spacing) + spacing / 2
    gz = b.plate_thickness_m + spacing / 2 + spacing * np.arange(-5, round(2.6 / spacing))
    return np.stack(np.meshgrid(g, gy, gz, indexing="ij"), axis=-1).reshape(-1, 3)


def test_a_heaped_bucket_of_particles_holds_the_rated_capacity():
    b = Bucket()
    s = 0.04
    pts = _lattice(b, s)
    phi = 0.6
    # Each lattice site stands for a cube s^3 of bulk material holding phi s^3 of solid.
    pose = BucketPose(np.array([12.0, 7.0, 0.8]), 2.0, -0.6, 0.05)
    world = pose.to_world(pts)
    v = loaded_volume_m3(world, phi * s**3, b, pose, packing_fraction=phi)
    assert v == pytest.approx(b.heaped_capacity_m3, rel=0.01)
    # Per-particle volumes give the same answer; particles elsewhere count nothing.
    v2 = loaded_volume_m3(world, np.full(len(pts), phi * s**3), b, pose, packing_fraction=phi)
    assert v2 == pytest.approx(v)
    above = world + np.array([0.0, 0.0, 10.0])
    assert loaded_volume_m3(above, phi * s**3, b, pose, packing_fraction=phi) == 0.0


def test_bad_input():
    b = Bucket()
    pose = BucketPose(np.zeros(3))
    with pytest.raises(InputError, match="packing_fraction"):
        loaded_volume_m3(np.zeros((2, 3)), 1e-4, b, pose, packing_fraction=0.0)
    with pytest.raises(InputError, match="particle_volume_m3"):
        loaded_volume_m3(np.zeros((2, 3)), np.ones(3), b, pose, packing_fraction=0.6)


def test_bank_volume_map_drops_by_the_loaded_volume_however_the_bed_packs():
    """A bed of spheres of mixed radii; the bucket takes those inside it, the rest loosen (spread up
    and out in plan): the map's drop is the loaded volume, to rounding, while the top surface would
    rise with the loosening."""
    rng = np.random.default_rng(3)
    b = Bucket()
    phi = 0.6
    grid = HeightGrid(np.zeros((40, 30)), 0.0, 0.0, 0.2)
    n = 4000
    pts = np.column_stack([rng.uniform(1.0, 7.0, n), rng.uniform(1.0, 5.0, n), rng.uniform(0.0, 1.5, n)])
    radii = rng.uniform(0.085, 0.115, len(pts))
    pose = BucketPose(np.array([3.0, 3.0, 0.3]), 0.0, -0.3, 0.0)
    inside = loaded_mask(pts, b, pose)
    assert 50 < inside.sum() < len(pts) // 2
    loaded = loaded_volume_m3(pts, 4.0 / 3.0 * np.pi * radii**3, b, pose, packing_fraction=phi)
    pre = bank_volume_map(pts, radii, grid, packing_fraction=phi)
    assert pre.z.sum() * 0.04 == pytest.approx((4.0 / 3.0 * np.pi * radii**3).sum() / phi, rel=1e-9)
    kept = pts[~inside]
    rest = kept * np.array([1.0, 1.0, 1.3]) + rng.normal(0.0, 0.1, kept.shape) * np.array([1.0, 1.0, 0.0])
    post = bank_volume_map(rest, radii[~inside], grid, packing_fraction=phi)
    assert (pre.z.sum() - post.z.sum()) * 0.04 == pytest.approx(loaded, rel=1e-9)
    top_pre = rasterize_top_surface(pts, radii, grid, empty_is_ground=True)
    top_post = rasterize_top_surface(rest, radii[~inside], grid, empty_is_ground=True)
    assert top_post.z.sum() > top_pre.z.sum()
    # A sphere's cube at the packing (side (V / phi)^(1/3), 0.23 m here) centred on a cell corner
    # shares its volume equally among the four cells it covers; a sphere off the grid is not on it.
    r = 0.12
    one = bank_volume_map(np.array([[1.0, 1.0, 0.1], [-1.0, 1.0, 0.1]]), r, grid, packing_fraction=phi)
    side = (4.0 / 3.0 * np.pi * r**3 / phi) ** (1 / 3)
    assert 0.2 < side < 0.4
    assert np.isclose(one.z.sum() * 0.04, 4.0 / 3.0 * np.pi * r**3 / phi)
    assert (one.z > 0).sum() == 4 and np.allclose(one.z[4:6, 4:6], 0.25 * one.z.sum())
    with pytest.raises(InputError, match="packing_fraction"):
        bank_volume_map(pts, radii, grid, packing_fraction=1.5)
