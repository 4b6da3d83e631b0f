"""The MPM domain's path variants (``wam.datagen.particle_paths``): geometry only, no simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wam.datagen.particle_paths import (
    LEVEL_CROWD_STYLE,
    SURFACE_STYLE,
    ParticlePathStyle,
    particle_scoop_path,
)
from wam.geometry.bucket import Bucket
from wam.geometry.scoop_path import scoop_path
from wam.geometry.trajectory import PHASE_CURL, PHASE_CUT


def _full_face_action():
    a = np.zeros(7)
    a[3], a[4] = 1.0, 1.0  # 4.5 m, 0.55 m
    return a


def test_surface_style_is_the_shared_path(bench_face):
    terrain, anchor = bench_face
    a = _full_face_action()
    ours = particle_scoop_path(terrain, a, anchor_xy=anchor, style=SURFACE_STYLE).trajectory
    shared = scoop_path(terrain, a, anchor_xy=anchor).trajectory
    np.testing.assert_array_equal(ours.lip_xyz, shared.lip_xyz)
    np.testing.assert_array_equal(ours.t_s, shared.t_s)


def test_crowd_path_drives_in_low_and_curls_once_full(bench_face):
    terrain, anchor = bench_face
    bucket = Bucket()
    a = _full_face_action()
    shared = scoop_path(terrain, a, anchor_xy=anchor)
    style = ParticlePathStyle(crowd_angle_deg=10.0, crowd_fill_target=1.1)
    crowd = particle_scoop_path(terrain, a, anchor_xy=anchor, bucket=bucket, style=style)
    cut = crowd.s_m > 0
    # The lip rises at most at the crowd angle from b and never above the surface-following profile.
    rise = crowd.edge_z_m[crowd.n_approach] + crowd.s_m[cut] * math.tan(math.radians(10.0))
    assert np.all(crowd.edge_z_m[cut] <= rise + 1e-9)
    follow = np.interp(crowd.s_m[cut], shared.s_m, shared.edge_z_m)
    assert np.all(crowd.edge_z_m[cut] <= follow + 1e-9)
    # On a 3 m face the bucket is full long before the 4.5 m cut: the crowd is shorter.
    length = float(np.linalg.norm(crowd.c_xy - crowd.b_xy))
    assert 1.0 < length < float(np.linalg.norm(shared.c_xy - shared.b_xy)) - 1.0
    # The material above the lip over the inner width at the curl is the fill target (to a frame).
    xy = crowd.b_xy + crowd.s_m[cut, None] * crowd.direction
    i, j = terrain.index_of(xy[:, 0], xy[:, 1])
    above = np.clip(terrain.z[i, j] - crowd.edge_z_m[cut], 0, None)
    volume = float(np.sum(above * np.diff(crowd.s_m, prepend=0.0)[cut])) * bucket.width_m
    target = 1.1 * bucket.heaped_capacity_m3
    assert target <= volume <= target + float(above.max()) * 0.1 * bucket.width_m + 1e-9
    # The trajectory is complete: cut frames then the curl at the shortened end.
    tr = crowd.trajectory
    tr.validate()
    assert (tr.phase == PHASE_CUT).any() and (tr.phase == PHASE_CURL).any()
    first_curl = np.flatnonzero(tr.phase == PHASE_CURL)[0]
    assert np.linalg.norm(tr.lip_xyz[first_curl - 1, :2] - crowd.c_xy) < 0.2


def test_style_changes_only_what_it_names(bench_face):
    terrain, anchor = bench_face
    a = _full_face_action()
    base = particle_scoop_path(terrain, a, anchor_xy=anchor).trajectory
    slow_curl = particle_scoop_path(terrain, a, anchor_xy=anchor,
                                    style=ParticlePathStyle(curl_time_s=3.0)).trajectory
    np.testing.assert_array_equal(slow_curl.lip_xyz, base.lip_xyz)  # same geometry
    assert slow_curl.t_s[-1] - base.t_s[-1] == pytest.approx(1.5)  # 1.5 s longer curl
    # The default MPM style is a crowd path.
    assert LEVEL_CROWD_STYLE.crowd_angle_deg is not None
