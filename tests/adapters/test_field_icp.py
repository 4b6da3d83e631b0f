"""Post-to-pre ICP: a correction is used only where it improves the fit on the unchanged terrain."""

from __future__ import annotations

import numpy as np

from wam.adapters.field.heightmap import (
    _tip_points_outside,
    align_post_to_pre,
    apply_transform,
    keyframe_points,
    voxel_means,
    window_masks,
)


def terrain(rng, shift=(0.0, 0.0, 0.0)):
    """A scan of an uneven 16 x 16 m surface (2 cm noise), displaced by ``shift`` [m]."""
    x, y = rng.uniform(-8.0, 8.0, (2, 40_000))
    z = 0.6 * np.sin(x / 1.7) + 0.4 * np.cos(y / 1.3) + 0.3 * np.sin((x + y) / 2.3)
    z += rng.normal(0, 0.02, x.size)
    return np.stack([x, y, z], axis=1) + np.asarray(shift)


def align(pre, post):
    return align_post_to_pre(pre, post, origin_xy=np.zeros(2), heading_rad=0.3, keep_out=(-1.0, 2.0, 1.5),
                             max_distance_m=0.5)


def test_clouds_that_already_match_are_left_as_they_are():
    rng = np.random.default_rng(0)
    icp = align(terrain(rng), terrain(rng))
    assert not icp.used and "does not improve the fit outside the sweep" in icp.reason
    assert np.array_equal(icp.transform, np.eye(4))
    assert icp.residual_before_m < 0.05 and np.isfinite(icp.residual_after_m)


def test_an_offset_post_cloud_is_corrected_and_its_residual_drops():
    rng = np.random.default_rng(1)
    shift = np.array([0.2, -0.1, 0.08])
    pre, post = terrain(rng), terrain(rng, shift)
    icp = align(pre, post)
    assert icp.used, icp.reason
    assert icp.residual_after_m < 0.5 * icp.residual_before_m
    # The correction takes the post cloud back onto the pre cloud: the shift's remainder is small.
    moved = apply_transform(post[:1000], icp.transform)
    assert np.linalg.norm((moved - post[:1000]).mean(axis=0) + shift) < 0.05


def _reference_voxel_means(points, voxel_m):
    """The sorted-key formulation: np.unique over voxel keys, sums with np.add.at in point order."""
    ijk = np.floor(points / voxel_m).astype(np.int64)
    ijk -= ijk.min(axis=0)
    span = ijk.max(axis=0) + 1
    key = (ijk[:, 0] * span[1] + ijk[:, 1]) * span[2] + ijk[:, 2]
    uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    sums = np.zeros((uniq.size, 3))
    np.add.at(sums, inv.reshape(-1), points)
    return sums / counts[:, None]


def test_voxel_means_are_the_floats_of_the_sorted_key_means():
    rng = np.random.default_rng(2)
    window = terrain(rng)  # a dense table of voxels
    spread = rng.uniform(-5e3, 5e3, (500, 3))  # a span too wide for one: the sorted path
    for pts in (window, spread, window[:1]):
        np.testing.assert_array_equal(voxel_means(pts, 0.3), _reference_voxel_means(pts, 0.3))


def test_tip_frame_points_are_those_of_the_matmul_and_mask():
    rng = np.random.default_rng(3)
    pts = terrain(rng) + np.array([351.7, -82.3, 4.1])
    origin, heading = np.array([352.1, -81.6, 0.0]), 0.7
    c, s = np.cos(heading), np.sin(heading)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    tip = (pts - origin) @ rot
    outside = ~((tip[:, 0] > -1.0) & (tip[:, 0] < 2.0) & (np.abs(tip[:, 1]) < 1.5))
    got = _tip_points_outside(pts, origin, rot, -1.0, 2.0, 1.5)
    # The same floats as numpy's matmul (the ICP's input: a log converts to the same bytes).
    np.testing.assert_array_equal(got, tip[outside])


def test_keyframe_points_are_those_of_the_numpy_steps():
    rng = np.random.default_rng(5)
    sensor = rng.normal(0.0, 15.0, (30_000, 3))
    yaw, pitch = 0.9, 0.05
    r_sw = np.ascontiguousarray(
        (np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
         @ np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])).T
    )
    offset = np.array([5123.4, -311.9, 2.2])
    box = (offset + np.array([3.0, 1.0, 0.5]), r_sw.T.copy(), np.array([4.0, 3.0, 3.0]))
    windows = np.array([[5110.0, 5134.0, -320.0, -296.0], [5100.0, 5124.0, -330.0, -306.0]])
    world, keep = keyframe_points(sensor, r_sw, offset, min_range_m=0.5, max_range_m=40.0, boxes=[box],
                                  windows=windows)
    # The same steps in numpy.
    rng_m = np.linalg.norm(sensor, axis=1)
    want = sensor[(rng_m >= 0.5) & (rng_m <= 40.0)] @ r_sw + offset
    local = np.abs((want - box[0]) @ box[1])
    free = ~np.all(local <= box[2], axis=1)
    np.testing.assert_array_equal(world, want)
    assert 0 < (~free).sum() < len(want)
    for (x0, x1, y0, y1), mask in zip(windows, keep, strict=True):
        inside = (want[:, 0] >= x0) & (want[:, 0] < x1) & (want[:, 1] >= y0) & (want[:, 1] < y1)
        np.testing.assert_array_equal(mask, free & inside)
    np.testing.assert_array_equal(window_masks(world, [box], windows), keep)
