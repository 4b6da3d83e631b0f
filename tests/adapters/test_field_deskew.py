"""De-skew of a spinning LiDAR's sweep: a wall seen while the loader drives and turns comes back straight.

The sweep is ray-cast against the plane x = WALL_X_M from the sensor's true pose at each column's
time, written as a real PointCloud2 with a per-point ``t`` field (uint32 ns since the stamp, as an
Ouster driver publishes it), read back, and taken to the world through the converter's pose clock
(interpolating a 100 Hz pose stream) by :func:`points_to_world`.
"""

from __future__ import annotations

import numpy as np
import pytest

from wam.adapters.field.convert import LogClock
from wam.adapters.field.heightmap import points_to_world
from wam.adapters.field.profile import load_profile
from wam.adapters.field.streams import JointSeries, LogStreams, PoseSeries
from wam.errors import InputError
from wam.geometry.rotation import rotation_matrices
from wam.io.ros.pointcloud2 import make_pointcloud2, read_points

WALL_X_M = 12.0
SPEED_MPS, YAW_RATE_RADPS = 3.0, np.deg2rad(20.0)  # driving at the wall while turning
SWEEP_S, STAMP_S = 0.1, 2.0
MOUNT_XYZ = np.array([1.3, 0.0, 2.5])
MOUNT_ROT = rotation_matrices(0.0, np.deg2rad(8.0), 0.0)


def _base(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The true motion: straight at +x with a yaw rate (a skid-steered turn), from the origin at t=0."""
    xyz = np.stack([SPEED_MPS * t_s, np.zeros_like(t_s), np.zeros_like(t_s)], axis=-1)
    return xyz, rotation_matrices(YAW_RATE_RADPS * t_s, 0.0, 0.0)


def _clock() -> LogClock:
    t = np.arange(0.0, 4.0, 0.01)
    xyz, rot = _base(t)
    joints = JointSeries(t, np.zeros_like(t), np.zeros_like(t))
    return LogClock(LogStreams(PoseSeries(t, xyz, rot), joints, np.zeros(0), np.zeros(0), "none", {}),
                    np.zeros(3))


def _sweep(columns: int = 512, rings: int = 16):
    """An organized cloud of the wall, each column at its own time in the sweep."""
    az = np.deg2rad(np.linspace(-40.0, 40.0, columns))
    el = np.deg2rad(np.linspace(-12.0, 8.0, rings))
    d_s = np.stack(np.broadcast_arrays(np.cos(el)[:, None] * np.cos(az), np.cos(el)[:, None] * np.sin(az),
                                       np.sin(el)[:, None]), axis=-1).reshape(-1, 3)
    t_rel = np.tile(np.arange(columns) / columns * SWEEP_S, rings)
    xyz, rot = _base(STAMP_S + t_rel)
    r_w = rot @ MOUNT_ROT
    origin = xyz + rot @ MOUNT_XYZ
    d_w = np.einsum("nij,nj->ni", r_w, d_s)
    rng = (WALL_X_M - origin[:, 0]) / d_w[:, 0]
    pts = d_s * rng[:, None]
    cloud = make_pointcloud2(
        {"x": pts[:, 0].astype(np.float32), "y": pts[:, 1].astype(np.float32),
         "z": pts[:, 2].astype(np.float32), "t": np.round(t_rel * 1e9).astype(np.uint32)},
        frame_id="os_sensor", stamp_ns=round(STAMP_S * 1e9), height=rings,
    )
    return read_points(cloud, ("x", "y", "z", "t"))


def test_a_known_motion_gives_a_straight_wall_back():
    pts = _sweep()
    clock = _clock()
    lidar = load_profile(None, overrides={"topics": {"lidars": [
        {"topic": "/os/points", "frame": "os_sensor", "time_field": "t", "time_unit": "ns"}]}}).lidars[0]
    assert (lidar.time_field, lidar.time_scale_s) == ("t", 1e-9)
    t_pts = STAMP_S + pts[:, 3] * lidar.time_scale_s
    world = points_to_world(pts[:, :3], t_pts, clock.pose_xyz_rot, extrinsic_rot=MOUNT_ROT,
                            extrinsic_xyz=MOUNT_XYZ)
    # The wall is the plane x = WALL_X_M: de-skewed, every point is on it (the grouping of point
    # times moves a point at most 0.7 mm here; the float32 points ~1 um).
    assert np.abs(world[:, 0] - WALL_X_M).max() < 0.002
    # Taken at the stamp, the sweep smears over the loader's motion (0.3 m in 0.1 s, plus the turn).
    skewed = points_to_world(pts[:, :3], STAMP_S, clock.pose_xyz_rot, extrinsic_rot=MOUNT_ROT,
                             extrinsic_xyz=MOUNT_XYZ)
    assert np.ptp(skewed[:, 0]) > 0.2


def test_lidar_time_field_options_are_checked():
    def lidar(**extra):
        return load_profile(None, overrides={"topics": {"lidars": [{"topic": "/p", "frame": "f", **extra}]}})

    assert lidar().lidars[0].time_field is None
    with pytest.raises(InputError, match=r"time_unit must be one of s, ms, us, ns, got 'sec'"):
        lidar(time_field="t", time_unit="sec")
    with pytest.raises(InputError, match=r"unknown key 'timefield'"):
        lidar(timefield="t")
