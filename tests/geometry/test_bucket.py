"""Bucket: ISO 7546 capacity, keypoints and footprint under rotations, mesh, interior test."""

from __future__ import annotations

import numpy as np
import pytest

from wam.geometry.bucket import Bucket, BucketPose, convex_hull_2d, heap_volume_m3


def _shoelace(poly):
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def test_default_capacity_is_six_cubic_metres_and_fits_the_corridor():
    b = Bucket()
    assert b.heaped_capacity_m3 == pytest.approx(6.0, rel=0.01)
    assert 3.1 <= b.width_m <= 3.3
    assert b.outer_width_m <= 3.3  # corridor +-1.65 m
    assert b.struck_capacity_m3 < b.heaped_capacity_m3
    assert b.interior_volume_m3(include_heap=False) == b.struck_capacity_m3


def test_heap_formula_matches_a_numerical_hip_roof():
    # 2:1 heap = half the distance to the strike rectangle's boundary, integrated on a fine grid.
    w, length = 3.2, 1.8
    n = 2000
    u = (np.arange(n) + 0.5) / n * length
    v = (np.arange(n) + 0.5) / n * w
    uu, vv = np.meshgrid(u, v, indexing="ij")
    h = 0.5 * np.minimum(np.minimum(uu, length - uu), np.minimum(vv, w - vv))
    numeric = h.sum() * (length / n) * (w / n)
    assert heap_volume_m3(strike_length_m=length, width_m=w) == pytest.approx(numeric, rel=1e-4)
    hip_roof = w * length**2 / 8 - length**3 / 24
    assert heap_volume_m3(strike_length_m=length, width_m=w) == pytest.approx(hip_roof)


def test_struck_capacity_is_trapezoid_minus_heel_fillet():
    b = Bucket(corner_radius_m=0.3)
    lf, hb, lt, t, r = (b.floor_length_m, b.back_height_m, b.top_length_m, b.plate_thickness_m,
                        b.corner_radius_m)
    # Section between the floor's upper face (z = t), the back and top plates and the strike line:
    # a trapezoid with parallel sides lf (floor) and lt (top plate) and height hb - t, minus the
    # heel fillet r^2 (1 - pi/4) (the polygonal arc leaves 0.3% of the fillet).
    area = 0.5 * (lf + lt) * (hb - t) - r * r * (1 - np.pi / 4)
    assert b.struck_capacity_m3 == pytest.approx(area * b.width_m, rel=1e-3)
    assert b.strike_length_m == pytest.approx(np.hypot(lf - lt, hb - t))


def test_keypoints_follow_heading_pitch_roll():
    b = Bucket()
    h = 0.5 * b.outer_width_m
    lip = np.array([10.0, 20.0, 0.5])
    psi, theta, phi = 0.7, 0.2, 0.1
    kp = b.edge_keypoints(BucketPose(lip, psi, theta, phi))
    # Hand rotation of the left corner (0, h, 0): Rx(phi), then Ry(theta), then Rz(psi).
    x1, y1, z1 = 0.0, h * np.cos(phi), h * np.sin(phi)
    x2, z2 = x1 * np.cos(theta) + z1 * np.sin(theta), -x1 * np.sin(theta) + z1 * np.cos(theta)
    left = lip + np.array([np.cos(psi) * x2 - np.sin(psi) * y1, np.sin(psi) * x2 + np.cos(psi) * y1, z2])
    assert np.allclose(kp[1], left)
    assert np.allclose(kp.mean(axis=0), lip)  # symmetric about the lip
    assert kp[1, 2] > kp[0, 2]  # positive roll lifts the left side
    # Batched poses give the same as one at a time.
    poses = BucketPose(np.tile(lip, (3, 1)), [0.0, psi, 1.0], [0.0, theta, -0.3], [0.0, phi, 0.05])
    batch = b.edge_keypoints(poses)
    assert batch.shape == (3, 2, 3)
    assert np.allclose(batch[1], kp)


def test_positive_pitch_puts_the_lip_lowest():
    b = Bucket()
    pose = BucketPose(np.zeros(3), 0.0, 0.3, 0.0)
    world = pose.to_world(b.hull_vertices_bucket)
    assert world[:, 2].min() == pytest.approx(0.0, abs=1e-12)  # lip on the ground, body above
    assert np.all(world[:, 2] >= -1e-12)
    # The floor's rear end rises by L sin(pitch).
    rear = pose.to_world(np.array([[-b.floor_length_m, 0.0, 0.0]]))[0]
    assert rear[2] == pytest.approx(b.floor_length_m * np.sin(0.3))


def test_footprint_is_the_rotated_rectangle_at_zero_pitch():
    b = Bucket()
    h, back = 0.5 * b.outer_width_m, b.floor_length_m + b.plate_thickness_m
    psi = 2.0
    fp = b.footprint(BucketPose(np.array([5.0, -3.0, 0.0]), psi, 0.0, 0.0))
    corners = convex_hull_2d(fp)
    assert len(corners) == 4
    assert _shoelace(fp) == pytest.approx(2 * h * back)  # CCW: positive area
    rect = np.array([[0, -h], [0, h], [-back, h], [-back, -h]])
    c, s = np.cos(psi), np.sin(psi)
    expected = rect @ np.array([[c, s], [-s, c]]) + [5.0, -3.0]
    for p in expected:
        assert np.min(np.linalg.norm(corners - p, axis=1)) < 1e-9


def test_footprint_of_a_curled_bucket_reaches_back_over_the_top_plate():
    b = Bucket()
    t = b.plate_thickness_m
    theta = -0.8  # lip up: the top plate swings back over the heel
    curled = b.footprint(BucketPose(np.zeros((2, 3)), [0.0, 0.4], [theta, theta], [0.0, 0.0]))
    assert curled.shape[0] == 2
    # Plan extent along x: from the lip (x' = 0) back to the outer top corner (-Lf - t, Hb + t),
    # x' = x cos(theta) + z sin(theta); across: the outer width.
    reach = (b.floor_length_m + t) * np.cos(theta) - (b.back_height_m + t) * np.sin(theta)
    for f in curled:
        assert _shoelace(f) == pytest.approx(reach * b.outer_width_m, rel=1e-9)
        # Convex and CCW: every turn is a left turn (or a repeated padding vertex).
        d = np.diff(np.vstack([f, f[:1]]), axis=0)
        cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
        assert np.all(cross >= -1e-12)


def test_mesh_is_watertight_with_the_plate_volume():
    b = Bucket()
    m = b.mesh()
    assert m.is_watertight and m.is_volume
    outer, cavity = abs(_shoelace(b.outer_profile_xz)), abs(_shoelace(b.cavity_profile_xz))
    expected = outer * b.outer_width_m - cavity * b.width_m
    assert m.volume == pytest.approx(expected, rel=1e-9)
    # Steel mass of a 6 m^3 loader bucket is a few tonnes.
    assert 1500 < m.volume * 7850 < 6000
    posed = b.mesh(BucketPose(np.array([1.0, 2.0, 3.0]), np.pi / 2, 0.0, 0.0))
    assert posed.volume == pytest.approx(m.volume)
    assert posed.bounds[1, 0] == pytest.approx(1.0 + 0.5 * b.outer_width_m)  # width now along x


def test_contains_monte_carlo_volume_matches_capacities(rng):
    b = Bucket()
    lo = np.array([-b.floor_length_m - 0.1, -0.5 * b.width_m - 0.1, -0.1])
    hi = np.array([1.0, 0.5 * b.width_m + 0.1, b.back_height_m + 1.0])
    n = 400_000
    pts = lo + rng.random((n, 3)) * (hi - lo)
    box = float(np.prod(hi - lo))
    heaped = b.contains(pts).mean() * box
    struck = b.contains(pts, include_heap=False).mean() * box
    assert heaped == pytest.approx(b.heaped_capacity_m3, rel=0.01)
    assert struck == pytest.approx(b.struck_capacity_m3, rel=0.01)
    # A pose moves the interior with the bucket.
    pose = BucketPose(np.array([3.0, 4.0, 1.0]), 1.1, 0.3, -0.1)
    world = pose.to_world(pts[:20000])
    assert np.array_equal(b.contains(world, pose), b.contains(pts[:20000]))


def test_inconsistent_dimensions_are_rejected():
    with pytest.raises(ValueError, match="back_height_m"):
        Bucket(back_height_m=0.1)
