"""Sweep mask and dig depth against hand-computed cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.geometry.bucket import Bucket
from wam.geometry.roi import roi_spec
from wam.geometry.sweep import sweep_and_dig_depth, sweep_and_dig_depth_many
from wam.geometry.trajectory import BucketTrajectory

SPEC = roi_spec("roi10")  # x in [-1, 9], y in [-5, 5], 0.2 m


def _straight(x0, x1, z, *, n=7, y=0.0, pitch=0.0, roll=0.0):
    x = np.linspace(x0, x1, n)
    return BucketTrajectory(np.linspace(0, 3, n), np.c_[x, np.full(n, y), np.full(n, z)], 0.0, pitch, roll,
                            np.ones(n))


def _cells(lo, hi, origin, res=0.2):
    """Indices of the cells whose interval overlaps (lo, hi) with positive length."""
    first = math.floor((lo - origin) / res + 1e-9)
    last = math.ceil((hi - origin) / res - 1e-9) - 1
    return first, last


def test_straight_pass_over_flat_ground_sweeps_a_rectangle():
    b = Bucket()
    back = b.floor_length_m + b.plate_thickness_m  # footprint reaches this far behind the lip
    half = 0.5 * b.outer_width_m
    sweep, depth = sweep_and_dig_depth(_straight(0.0, 6.0, 0.0), b, SPEC, np.zeros(SPEC.shape))
    i0, i1 = _cells(max(0.0 - back, SPEC.x_min_m), 6.0, SPEC.x_min_m)
    j0, j1 = _cells(-half, half, SPEC.y_min_m)
    expected = np.zeros(SPEC.shape, dtype=np.uint8)
    expected[i0:i1 + 1, j0:j1 + 1] = 1
    assert np.array_equal(sweep, expected)
    # Width: +-1.63 m touches the cells [-1.8, -1.6] and [1.6, 1.8]: 18 cells; length: -1 to 6 m: 35.
    assert (j1 - j0 + 1, i1 - i0 + 1) == (18, 35)
    assert np.all(depth == 0.0)  # riding on the surface digs nothing


def test_sweep_length_adds_the_footprint_behind_the_start():
    b = Bucket()
    back = b.floor_length_m + b.plate_thickness_m
    sweep, _ = sweep_and_dig_depth(_straight(3.0, 5.0, 0.0), b, SPEC, np.zeros(SPEC.shape))
    rows = np.flatnonzero(sweep.any(axis=1))
    i0, i1 = _cells(3.0 - back, 5.0, SPEC.x_min_m)
    assert (rows[0], rows[-1]) == (i0, i1)
    assert len(rows) == i1 - i0 + 1


def test_dig_depth_on_a_flat_slab_is_the_cut_depth():
    b = Bucket()
    slab, cut = 0.8, 0.35
    heights = np.full(SPEC.shape, slab)
    heights[:, :5] = np.nan  # a strip without data stays 0 in the dig depth
    sweep, depth = sweep_and_dig_depth(_straight(0.0, 5.0, slab - cut, pitch=0.1), b, SPEC, heights)
    swept = sweep == 1
    assert np.allclose(depth[swept & np.isfinite(heights)], cut, atol=1e-6)
    assert np.all(depth[~swept] == 0)
    assert depth.dtype == np.float32 and sweep.dtype == np.uint8


def test_dig_depth_is_truncated_at_zero_and_takes_the_lowest_pass():
    b = Bucket()
    heights = np.full(SPEC.shape, 0.2)
    # Approach 0.5 m above the slab, then drop to 0.1 m below it for the last two metres.
    x = np.array([0.0, 2.0, 2.0, 4.0])
    z = np.array([0.7, 0.7, 0.1, 0.1])
    tr = BucketTrajectory(np.arange(4.0), np.c_[x, np.zeros(4), z], 0.0, 0.0, 0.0, [0, 0, 1, 1])
    sweep, depth = sweep_and_dig_depth(tr, b, SPEC, heights)
    xs, ys = SPEC.cell_centers_local()
    centre = np.abs(ys) < 1.0
    reached = (xs > 2.0 - b.floor_length_m) & (xs < 4.0)  # covered by a frame with the edge at 0.1 m
    early = xs < 2.0 - b.floor_length_m - b.plate_thickness_m - 0.2
    assert np.allclose(depth[np.ix_(reached, centre)], 0.1, atol=1e-6)
    assert np.all(depth[np.ix_(early, centre)] == 0)  # only the high approach passed: truncated
    assert sweep[np.ix_(early, centre)].all()


def test_rolled_edge_digs_deeper_on_the_low_side():
    b = Bucket()
    roll = 0.05
    _, depth = sweep_and_dig_depth(_straight(0.0, 6.0, 0.0, roll=roll), b, SPEC, np.zeros(SPEC.shape))
    xs, ys = SPEC.cell_centers_local()
    h = 0.5 * b.outer_width_m
    inner = np.abs(ys) < h * np.cos(roll) - 0.1
    row = np.searchsorted(xs, 3.0)
    # Edge height along the rolled edge: z(y) = y tan(roll); below ground on the right (-y).
    expected = np.maximum(-ys[inner] * np.tan(roll), 0.0)
    assert np.allclose(depth[row, inner], expected, atol=1e-6)
    assert depth[row, inner][0] > 0 and depth[row, inner][-1] == 0


def test_heading_rotates_the_sweep():
    b = Bucket()
    n = 7
    y = np.linspace(-3.0, 3.0, n)
    lip = np.c_[np.full(n, 4.0), y, np.zeros(n)]
    tr = BucketTrajectory(np.arange(n), lip, np.pi / 2, 0.0, 0.0, np.ones(n))
    sweep, _ = sweep_and_dig_depth(tr, b, SPEC, np.zeros(SPEC.shape))
    half, back = 0.5 * b.outer_width_m, b.floor_length_m + b.plate_thickness_m
    i0, i1 = _cells(4.0 - half, 4.0 + half, SPEC.x_min_m)
    j0, j1 = _cells(-3.0 - back, 3.0, SPEC.y_min_m)  # facing +y: the body trails towards -y
    expected = np.zeros(SPEC.shape, dtype=np.uint8)
    expected[i0:i1 + 1, j0:j1 + 1] = 1
    assert np.array_equal(sweep, expected)


def test_batch_equals_single_calls():
    b = Bucket()
    rng = np.random.default_rng(5)
    heights = rng.uniform(0.0, 1.0, SPEC.shape)
    trs = [_straight(0.0, 4.0 + k, 0.2 * k, y=0.5 * k - 1, pitch=0.05 * k, roll=0.02 * k) for k in range(4)]
    sw, dd = sweep_and_dig_depth_many(trs, b, SPEC, np.stack([heights] * 4))
    for k, tr in enumerate(trs):
        s1, d1 = sweep_and_dig_depth(tr, b, SPEC, heights)
        assert np.array_equal(sw[k], s1) and np.array_equal(dd[k], d1)
    with pytest.raises(ValueError, match="heights must have shape"):
        sweep_and_dig_depth_many(trs, b, SPEC, heights[None])
