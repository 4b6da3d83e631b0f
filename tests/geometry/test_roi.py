"""ROI specs, frames and bilinear resampling of world grids."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid, workspace_grid
from wam.geometry.roi import ROI_PRESETS, RoiFrame, RoiSpec, resample_to_roi, roi_frame_for, roi_spec
from wam.geometry.trajectory import BucketTrajectory


def test_presets_and_extents():
    assert {k: s.cells for k, s in ROI_PRESETS.items()} == {"roi5": 25, "roi10": 50, "global60": 300}
    s = roi_spec("ROI-10")
    assert (s.x_min_m, s.y_min_m, s.size_m, s.resolution_m) == (-1.0, -5.0, 10.0, 0.2)
    xs, ys = s.cell_centers_local()
    assert xs[0] == pytest.approx(-0.9) and xs[-1] == pytest.approx(8.9)
    assert ys[0] == pytest.approx(-4.9) and ys[-1] == pytest.approx(4.9)
    g = roi_spec(300)
    assert g.world_fixed and (g.x_min_m, g.y_min_m, g.size_m) == (0.0, 0.0, 60.0)
    assert roi_spec(25) is ROI_PRESETS["roi5"]
    assert roi_spec(40).y_min_m == pytest.approx(-4.0)
    with pytest.raises(InputError, match="unknown ROI 'roi7'"):
        roi_spec("roi7")


def test_frame_maps_are_inverse_and_rotate_by_hand():
    f = RoiFrame(10.0, 20.0, np.pi / 2)
    assert np.allclose(f.to_world([1.0, 0.0]), [10.0, 21.0])  # local x points along world +y
    assert np.allclose(f.to_world([0.0, 1.0]), [9.0, 20.0])
    pts = np.random.default_rng(0).normal(size=(50, 2)) * 10
    assert np.allclose(f.to_local(f.to_world(pts)), pts)
    c = f.cell_centers_world(RoiSpec(4, x_min_m=0.0, y_min_m=0.0))
    assert c.shape == (4, 4, 2)
    assert np.allclose(c[1, 0], [10.0 - 0.1, 20.0 + 0.3])


def test_roi_frame_is_the_keypoint_midpoint_at_the_first_frame():
    b = Bucket()
    tr = BucketTrajectory([0, 1], [[30.0, 12.0, 0.4], [25.0, 12.0, 0.1]], [np.pi, np.pi], [0.1, 0.1],
                          [0.05, 0.05], [0, 1])
    f = roi_frame_for(tr, b, roi_spec("roi10"))
    kp = b.edge_keypoints(tr.poses()[0])
    assert (f.x_m, f.y_m) == pytest.approx(tuple(kp.mean(axis=0)[:2]))
    assert f.heading_rad == pytest.approx(np.pi)
    assert roi_frame_for(tr, b, roi_spec("global60")) == RoiFrame(0.0, 0.0, 0.0)


def _linear_world():
    xs = (np.arange(300) + 0.5) * 0.2
    z = 1.0 + 0.3 * xs[:, None] - 0.2 * xs[None, :]
    return workspace_grid(z), lambda x, y: 1.0 + 0.3 * x - 0.2 * y


def test_bilinear_resampling_of_a_linear_function_is_exact():
    grid, fn = _linear_world()
    spec = roi_spec("roi10")
    frame = RoiFrame(31.37, 22.81, 2.2)
    h, v = resample_to_roi(grid, frame, spec)
    c = frame.cell_centers_world(spec)
    assert h.dtype == np.float32 and v.dtype == np.uint8
    assert v.all()
    assert np.allclose(h, fn(c[..., 0], c[..., 1]), atol=2e-6, rtol=0)


def test_world_fixed_resampling_is_the_identity():
    grid, _ = _linear_world()
    h, v = resample_to_roi(grid, RoiFrame(), roi_spec("global60"))
    assert v.all()
    assert np.allclose(h, grid.z, atol=1e-5)


def test_cells_without_data_are_invalid_never_zero():
    grid, _ = _linear_world()
    grid.z[150:160, 100:110] = np.nan
    spec = roi_spec("roi10")
    frame = RoiFrame(57.0, 31.0, 0.0)  # ROI x runs to 66 m: beyond the 60 m grid
    h, v = resample_to_roi(grid, frame, spec)
    xs, _ = spec.cell_centers_local()
    outside = (57.0 + xs) > 60.0
    assert not v[outside].any() and np.isnan(h[outside]).all()
    assert v[~outside].all()
    # Around the hole (grid cells x in [30, 32], y in [20, 22] m): a cell is invalid iff its bilinear
    # stencil (grid centres within 0.2 m) reaches a NaN centre: x in (29.9, 32.1), y in (19.9, 22.1).
    frame = RoiFrame(31.05, 21.05, 0.0)
    h2, v2 = resample_to_roi(grid, frame, spec)
    c = frame.cell_centers_world(spec)
    zone = (c[..., 0] > 29.9) & (c[..., 0] < 32.1) & (c[..., 1] > 19.9) & (c[..., 1] < 22.1)
    assert zone.sum() == 10 * 11  # x: the ROI starts at 30.05 m, so centres 30.15..32.05; y: 19.95..22.05
    assert np.array_equal(v2 == 0, zone)
    assert np.array_equal(np.isnan(h2), zone)


def test_grids_of_other_extents_and_bad_grids():
    grid = HeightGrid(np.ones((10, 10)), x0_m=-1.0, y0_m=-1.0, resolution_m=0.5)
    h, v = resample_to_roi(grid, RoiFrame(), RoiSpec(10, x_min_m=-1.0, y_min_m=-1.0))
    assert v.all() and np.allclose(h, 1.0)
    with pytest.raises(InputError, match="2-D"):
        resample_to_roi(HeightGrid(np.ones(5)), RoiFrame(), roi_spec(25))
