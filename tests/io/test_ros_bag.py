"""Bags written with rosbags round-trip through wam's reader (mcap and sqlite3); bad bags fail clearly."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.io.ros.bag import BagReader, BagWriter, stamp_ns, time_msg
from wam.io.ros.pointcloud2 import make_pointcloud2, read_points


def _write(path, storage, rng):
    pts = rng.normal(size=(50, 3)).astype(np.float32)
    with BagWriter(path, storage=storage) as w:
        T = w.types
        for k in range(5):
            cloud = make_pointcloud2(
                {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]},
                frame_id="lidar_front",
                stamp_ns=k * 100_000_000,
            )
            w.write("/lidar/front/points", k * 100_000_000, cloud)
            js = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=time_msg(k * 100_000_000 + 7), frame_id=""),
                name=["boom", "bucket"],
                position=np.array([0.1 * k, -0.2 * k]),
                velocity=np.zeros(0),
                effort=np.zeros(0),
            )
            w.write("/loader/joint_states", k * 100_000_000 + 7, js)
        w.write("/loader/scoop_volume", 450_000_000, T["std_msgs/msg/Float64"](data=2.5))
    return pts


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip(tmp_path, rng, storage):
    path = tmp_path / f"bag_{storage}"
    pts = _write(path, storage, rng)
    with BagReader(path) as bag:
        assert bag.topics == {
            "/lidar/front/points": "sensor_msgs/msg/PointCloud2",
            "/loader/joint_states": "sensor_msgs/msg/JointState",
            "/loader/scoop_volume": "std_msgs/msg/Float64",
        }
        clouds = list(bag.messages("/lidar/front/points", ("sensor_msgs/msg/PointCloud2",)))
        assert [t for t, _ in clouds] == [k * 100_000_000 for k in range(5)]
        np.testing.assert_array_equal(read_points(clouds[3][1]), pts.astype(np.float64))
        joints = list(bag.messages("/loader/joint_states", ("sensor_msgs/msg/JointState",)))
        assert [stamp_ns(m.header.stamp) for _, m in joints] == [k * 100_000_000 + 7 for k in range(5)]
        np.testing.assert_allclose(joints[4][1].position, [0.4, -0.8])
        assert list(joints[0][1].name) == ["boom", "bucket"]
        ((_, label),) = bag.messages("/loader/scoop_volume", ("std_msgs/msg/Float64",))
        assert label.data == 2.5
        # All topics together come in time order.
        times = [t for _, t, _ in bag.raw(bag.topics)]
        assert times == sorted(times) and len(times) == 11


def test_missing_topic_lists_the_bag_topics(tmp_path, rng):
    path = tmp_path / "bag"
    _write(path, "mcap", rng)
    with BagReader(path) as bag, pytest.raises(InputError) as err:
        bag.require("/rtk/odom", ("nav_msgs/msg/Odometry",))
    msg = str(err.value)
    assert str(path) in msg and "/rtk/odom is missing" in msg
    assert "/lidar/front/points [sensor_msgs/msg/PointCloud2]" in msg and "/loader/joint_states" in msg


def test_wrong_message_type(tmp_path, rng):
    path = tmp_path / "bag"
    _write(path, "mcap", rng)
    with BagReader(path) as bag, pytest.raises(InputError, match="has type std_msgs/msg/Float64, expected"):
        list(bag.messages("/loader/scoop_volume", ("std_msgs/msg/Float32",)))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_truncated_bag(tmp_path, rng, storage):
    path = tmp_path / "bag"
    _write(path, storage, rng)
    (data,) = [p for p in path.iterdir() if p.suffix in (".mcap", ".db3")]
    raw = data.read_bytes()
    data.write_bytes(raw[: len(raw) // 3])
    with pytest.raises(InputError, match=str(path)):
        with BagReader(path) as bag:
            for topic in bag.topics:
                for _t, _m in bag.messages(topic, (bag.topics[topic],)):
                    pass


def test_corrupt_message_names_topic_and_time(tmp_path):
    path = tmp_path / "bag"
    with BagWriter(path) as w:
        w.write_raw("/rtk/odom", "nav_msgs/msg/Odometry", 1_500_000_000, b"\x00\x01\x00\x00garbage")
    with BagReader(path) as bag, pytest.raises(InputError, match=r"topic /rtk/odom: message at t=1\.500 s"):
        list(bag.messages("/rtk/odom", ("nav_msgs/msg/Odometry",)))


def test_not_a_bag(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        BagReader(tmp_path / "nothing")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not an mcap file at all")
    with pytest.raises(InputError, match=r"junk\.mcap"):
        BagReader(junk)
