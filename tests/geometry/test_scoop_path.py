"""The deterministic scoop-path generator: points, spacing, edge profile, curl/lift, corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.geometry.action import to_normalized
from wam.geometry.grid import workspace_grid
from wam.geometry.scoop_path import ScoopPathConfig, corridor_height, scoop_path, scoop_profiles
from wam.geometry.trajectory import PHASE_APPROACH, PHASE_CURL, PHASE_CUT, PHASE_LIFT


def _ramp_terrain(x_face=40.0, slope_deg=34.0):
    """Flat ground for x > x_face, rising at slope_deg towards -x (a face on the +x side)."""
    g = workspace_grid()
    xs, _ = g.cell_centers()
    h = np.maximum(x_face - xs, 0.0) * math.tan(math.radians(slope_deg))
    g.z[:] = np.minimum(h, 8.0)[:, None]
    return g


def _action(heading_deg=180.0, offset=0.0, d_app=4.0, length=3.5, depth=0.4, speed=1.0, curl_deg=48.0):
    q = np.array([math.radians(heading_deg), offset, d_app, length, depth, speed, math.radians(curl_deg)])
    return to_normalized(q)


def test_points_follow_the_definitions():
    terrain = _ramp_terrain()
    cfg = ScoopPathConfig()
    path = scoop_path(terrain, _action(d_app=3.0, length=4.0), anchor_xy=np.array([30.0, 30.0]), config=cfg)
    assert path.face_found
    # b is where the line (along -x from the +x side) first rises above the threshold.
    x_thr = 40.0 - cfg.face_threshold_m / math.tan(math.radians(34.0))
    assert path.b_xy[0] == pytest.approx(x_thr, abs=0.15)
    assert path.b_xy[1] == pytest.approx(30.0, abs=1e-9)
    assert np.allclose(path.e_xy, path.b_xy + np.array([3.0, 0.0]), atol=1e-9)
    assert np.allclose(path.c_xy, path.b_xy - np.array([4.0, 0.0]), atol=1e-9)


def test_lateral_offset_shifts_the_line_to_the_loaders_left():
    terrain = _ramp_terrain()
    a = scoop_path(terrain, _action(offset=1.0), anchor_xy=np.array([30.0, 30.0]))
    # Heading pi: the loader's left is -y.
    assert a.b_xy[1] == pytest.approx(29.0, abs=1e-9)


def test_trajectory_spacing_phases_and_edge_above_ground():
    terrain = _ramp_terrain()
    path = scoop_path(terrain, _action(depth=0.55, length=4.5), anchor_xy=np.array([30.0, 30.0]))
    tr = path.trajectory.validate()
    cut = (tr.phase == PHASE_APPROACH) | (tr.phase == PHASE_CUT)
    steps = np.linalg.norm(np.diff(tr.lip_xyz[cut], axis=0), axis=1)
    assert steps.max() <= 0.1 + 1e-9
    assert set(np.unique(tr.phase)) == {PHASE_APPROACH, PHASE_CUT, PHASE_CURL, PHASE_LIFT}
    assert np.all(np.diff(tr.t_s) >= 0)
    assert np.all(path.edge_z_m >= 0.0)
    # The edge stays below the surface along the cut and reaches d_max in the middle.
    cutting = path.s_m >= 0.0
    x = path.b_xy[0] - path.s_m[cutting]
    surface = np.maximum(40.0 - x, 0.0) * math.tan(math.radians(34.0))
    depth = surface - path.edge_z_m[cutting]
    assert depth.max() == pytest.approx(0.55, abs=0.03)
    assert depth.min() >= -0.02
    # Curl and lift raise the lip.
    z_c = tr.lip_xyz[tr.phase == PHASE_CUT][-1, 2]
    assert tr.lip_xyz[tr.phase == PHASE_CURL][-1, 2] > z_c + 0.5
    assert tr.lip_xyz[-1, 2] > tr.lip_xyz[tr.phase == PHASE_CURL][-1, 2] + 1.0


def test_deeper_cuts_put_the_edge_lower():
    terrain = _ramp_terrain()
    shallow = scoop_path(terrain, _action(depth=0.2), anchor_xy=np.array([30.0, 30.0]))
    deep = scoop_path(terrain, _action(depth=0.55), anchor_xy=np.array([30.0, 30.0]))
    assert np.all(deep.edge_z_m <= shallow.edge_z_m + 1e-12)
    assert deep.edge_z_m.sum() < shallow.edge_z_m.sum()


def test_no_face_is_reported():
    terrain = workspace_grid()
    path = scoop_path(terrain, _action(), anchor_xy=np.array([30.0, 30.0]))
    assert not path.face_found
    assert np.all(path.edge_z_m == 0.0)


def test_corridor_height_sees_a_block_behind_the_entry():
    terrain = workspace_grid()
    terrain.z[240:245, 148:152] = 0.8  # x 48-49 m, y 29.6-30.4 m
    e = np.array([40.0, 30.0])
    assert corridor_height(terrain, e, math.pi) == pytest.approx(0.8)  # 8-9 m behind e along +x
    assert corridor_height(terrain, e, 0.0) == 0.0  # behind is now -x
    # The batched kernel agrees with the reference function.
    prof = scoop_profiles(terrain, _action(), np.array([30.0, 30.0]))
    assert prof.corridor_height_m[0] == pytest.approx(corridor_height(terrain, prof.e_xy[0], math.pi))


def test_batch_rows_equal_single_calls():
    terrain = _ramp_terrain()
    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, size=(6, 7))
    prof = scoop_profiles(terrain, a, np.array([30.0, 30.0]))
    for k in range(6):
        one = scoop_path(terrain, a[k], anchor_xy=np.array([30.0, 30.0]))
        assert np.array_equal(one.b_xy, prof.b_xy[k])
        assert np.array_equal(one.edge_z_m, prof.edge_z_m[k, : prof.frames(k)])
