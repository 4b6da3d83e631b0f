"""Post-to-pre ICP: a correction is used only where it improves the fit on the unchanged terrain."""

from __future__ import annotations

import numpy as np

from wam.adapters.field.heightmap import align_post_to_pre, apply_transform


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
