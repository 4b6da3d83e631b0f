"""Simulated loader sensors: ray-cast LiDARs, RTK, angle sensors, labels, and the written bag."""

from __future__ import annotations

import numpy as np
import pytest

from wam.datagen.field_sim.lidar import LidarSpec, cast_rays, default_lidars, surface_height
from wam.datagen.field_sim.log import Scoop, simulate_field_log, truth_path
from wam.datagen.field_sim.minslope_source import MinSlopeScoops
from wam.datagen.field_sim.motion import MotionOptions, reachable_path, scoop_states
from wam.datagen.field_sim.sensors import AngleSensorModel, RtkModel, VolumeLabelModel
from wam.errors import InputError
from wam.geometry.grid import HeightGrid, workspace_grid
from wam.geometry.linkage import LoaderKinematics
from wam.geometry.trajectory import PHASE_LIFT, BucketTrajectory
from wam.io.ros.bag import BagReader
from wam.io.ros.pointcloud2 import read_points


def _cone():
    g = workspace_grid()
    xs, ys = g.cell_centers()
    x, y = np.meshgrid(xs, ys, indexing="ij")
    g.z[:] = np.clip(4.0 - np.hypot(x - 30, y - 30) * np.tan(np.deg2rad(35)), 0, None)
    return g


def test_flat_ground_ranges_are_exact():
    grid = HeightGrid(np.zeros((100, 100)), 0.0, 0.0, 0.2)
    el = np.deg2rad(np.array([-5.0, -15.0, -30.0, -60.0, 10.0]))
    dirs = np.stack([np.cos(el), np.zeros_like(el), np.sin(el)], axis=1)
    r = cast_rays(grid, np.array([5.0, 10.0, 3.0]), dirs, max_range_m=60.0)
    np.testing.assert_allclose(r[:4], 3.0 / np.sin(-el[:4]), rtol=1e-7)
    assert np.isinf(r[4])  # looking up: no return


def test_hits_lie_on_the_surface_and_the_pile_occludes():
    grid = _cone()
    spec = default_lidars()[0]
    origin = np.array([14.0, 30.0, 3.4])
    dirs = spec.beam_directions()
    r = cast_rays(grid, origin, dirs, max_range_m=60.0)
    hit = np.isfinite(r)
    p = origin + r[hit, None] * dirs[hit]
    np.testing.assert_allclose(p[:, 2], surface_height(grid, p[:, 0], p[:, 1]), atol=1e-5)
    # Nothing behind the pile's crest is seen from the front: the far side is occluded.
    far_side = (p[:, 0] > 31.0) & (np.abs(p[:, 1] - 30.0) < 2.0) & (p[:, 2] > 0.5)
    assert hit.mean() > 0.5 and not far_side.any()


def test_box_occluder_returns_its_surface():
    grid = HeightGrid(np.zeros((100, 100)), 0.0, 0.0, 0.2)
    d = np.array([[1.0, 0.0, -0.2]]) / np.hypot(1.0, 0.2)
    box = (np.array([8.0, 10.0, 2.0]), np.eye(3), np.array([0.5, 1.0, 3.0]))
    (r,) = cast_rays(grid, np.array([5.0, 10.0, 3.0]), d, max_range_m=60.0, boxes=[box])
    assert r == pytest.approx(2.5 * np.hypot(1.0, 0.2), rel=1e-9)


def test_beam_pattern():
    spec = LidarSpec("l", "/l", (0, 0, 0), (0, 0, 0))
    d = spec.beam_directions()
    assert d.shape == (spec.rings * spec.columns, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0)
    el = np.rad2deg(np.arcsin(d[:: spec.columns, 2]))
    np.testing.assert_allclose(el, spec.vertical_deg)
    down = np.diff(np.asarray(spec.vertical_deg)[np.asarray(spec.vertical_deg) < -2])
    assert down[-1] < down[0]  # beams packed toward the horizon


def test_sensor_models(rng):
    angles = AngleSensorModel()
    true = rng.uniform(-1, 1, 20000)
    meas = angles.measure(true, rng)
    q = meas / angles.resolution_rad
    np.testing.assert_allclose(q, np.round(q), atol=1e-9)
    assert np.std(meas - true) == pytest.approx(
        np.hypot(angles.sigma_rad, angles.resolution_rad / np.sqrt(12)), rel=0.05
    )
    rtk = RtkModel()
    err = rtk.errors(np.arange(0, 2000, 0.05), rng)
    assert np.std(err[:, 2]) == pytest.approx(np.hypot(rtk.sigma_v_m, rtk.white_m), rel=0.25)
    # Drift: errors 0.05 s apart are nearly the same, errors far apart are not.
    c_near = np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]
    c_far = np.corrcoef(err[:-2000, 0], err[2000:, 0])[0, 1]
    assert c_near > 0.8 and abs(c_far) < 0.2
    labels = VolumeLabelModel()
    out = [labels.label(4.0, rng) for _ in range(4000)]
    lost = sum(v is None for v in out) / len(out)
    vals = np.array([v for v in out if v is not None])
    assert lost == pytest.approx(labels.p_missing, abs=0.015)
    assert np.std(vals - 4.0) == pytest.approx(labels.sigma_m3(4.0), rel=0.08)


class _ConeScoops:
    """A tiny scoop source for writer tests: straight cuts into a cone (not a physical scoop)."""

    def __init__(self):
        self.terrain = _cone()

    def next_scoop(self) -> Scoop:
        pre = self.terrain.copy()
        s = np.linspace(0, 1, 40)
        lip = np.column_stack(
            [20.0 + 7.0 * s, np.full(40, 30.0), np.where(s < 0.8, 0.05, 0.05 + (s - 0.8) * 8)]
        )
        traj = BucketTrajectory(
            s * 10.0, lip, 0.0, np.where(s < 0.6, 0.0, -(s - 0.6) * 2.0), 0.0, np.digitize(s, [0.4, 0.6, 0.8])
        )
        post = pre.copy()
        post.z[120:135, 142:158] = np.maximum(post.z[120:135, 142:158] - 0.3, 0.0)
        self.terrain = post
        return Scoop(pre, post, traj, float((pre.z - post.z).sum() * 0.04))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_log(tmp_path, storage):
    from wam.datagen.field_sim.log import FieldSimOptions

    bag = tmp_path / "log"
    simulate_field_log(
        bag, _ConeScoops(), events=2, seed=3, options=FieldSimOptions(storage=storage), progress=False
    )
    with BagReader(bag) as b:
        assert b.topics == {
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/rtk/odom": "nav_msgs/msg/Odometry",
            "/loader/joint_states": "sensor_msgs/msg/JointState",
            "/loader/scoop_volume": "std_msgs/msg/Float64",
            "/lidar/front/points": "sensor_msgs/msg/PointCloud2",
            "/lidar/left/points": "sensor_msgs/msg/PointCloud2",
            "/lidar/right/points": "sensor_msgs/msg/PointCloud2",
        }
        clouds = list(b.messages("/lidar/front/points", ("sensor_msgs/msg/PointCloud2",)))
        assert len(clouds) == 2 * 8
        _, c = clouds[0]
        spec = default_lidars()[0]
        assert (c.height, c.width, c.point_step) == (spec.rings, spec.columns, 32) and not c.is_dense
        assert [f.name for f in c.fields] == ["x", "y", "z", "intensity", "ring"]
        pts = read_points(c)
        assert 0 < len(pts) < c.height * c.width  # dropouts and sky are NaN
    t = np.load(truth_path(bag))
    assert t["pre"].shape == (2, 120, 120) and t["volume_m3"].shape == (2,)
    assert (t["t_pre1"] <= t["t_scoop0"]).all() and (t["t_scoop1"] < t["t_post0"]).all()
    with pytest.raises(InputError, match="exists already"):
        simulate_field_log(bag, _ConeScoops(), events=1, seed=3, progress=False)


def test_failed_simulation_leaves_nothing(tmp_path):
    class Broken(_ConeScoops):
        def next_scoop(self):
            raise RuntimeError("simulator crashed")

    with pytest.raises(RuntimeError):
        simulate_field_log(tmp_path / "log", Broken(), events=2, seed=0, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_the_loader_lifts_no_higher_than_its_boom_reaches():
    """MinSlope's lift raises the lip higher than the model loader's boom reaches (hinge pin about
    4.2 m at loader.xml's 0.6 rad stop): the simulated loader holds the boom just short of its stop,
    and the path it follows (the truth's) is where its angles put the lip."""
    kin = LoaderKinematics.from_profile({}, source="test")
    motion = MotionOptions()
    top = kin.joint_range_rad("boom")[1] - motion.boom_stop_margin_rad
    scoop = MinSlopeScoops(seed=0).next_scoop()
    path = reachable_path(scoop.trajectory, kin, scoop.pre, options=motion)
    lowered = path.lip_xyz[:, 2] < scoop.trajectory.lip_xyz[:, 2]
    assert lowered.any() and (path.phase[lowered] == PHASE_LIFT).all()
    np.testing.assert_array_equal(path.lip_xyz[~lowered], scoop.trajectory.lip_xyz[~lowered])
    np.testing.assert_array_equal(path.pitch_rad, scoop.trajectory.pitch_rad)
    keys = scoop_states(path, kin, scoop.pre, 0.0, options=motion)
    assert keys.boom_rad.max() <= top + 1e-9
    np.testing.assert_allclose(keys.boom_rad[lowered], top, atol=1e-6)
    fk = kin.forward(keys.boom_rad, keys.bucket_rad)
    np.testing.assert_allclose(keys.base_xyz[:, 2] + fk["lip"][:, 2], path.lip_xyz[:, 2], atol=1e-6)
    np.testing.assert_allclose(fk["pitch"], path.pitch_rad, atol=1e-9)
