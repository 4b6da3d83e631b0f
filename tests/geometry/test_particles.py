"""Loaded volume from particles inside the bucket."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.particles import loaded_volume_m3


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
