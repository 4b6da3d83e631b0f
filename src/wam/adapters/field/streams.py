"""The small streams of a loader log read into arrays: RTK poses, angle sensors, labels, extrinsics.

Each stream is checked as it is read: message types, joint names, finite values, unit quaternions
and time that never goes backwards. Every problem is one :class:`InputError` naming the bag, the
topic and the time.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from wam.adapters.field.profile import LogProfile
from wam.errors import InputError
from wam.geometry.rotation import quaternion_to_matrix, rotation_matrices
from wam.io.ros.bag import BagReader, stamp_ns

__all__ = [
    "POSE_TYPES",
    "Extrinsic",
    "JointSeries",
    "LogStreams",
    "PoseSeries",
    "read_extrinsics",
    "read_labels",
    "read_streams",
]

POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
JOINT_TYPES = ("sensor_msgs/msg/JointState",)
LABEL_TYPES = ("std_msgs/msg/Float64", "std_msgs/msg/Float32")
TF_TYPES = ("tf2_msgs/msg/TFMessage",)
# A loader's sensors sit on the machine: an extrinsic farther than this from the rear axle is wrong.
MAX_MOUNT_DISTANCE_M = 8.0


@dataclass
class PoseSeries:
    """base_link poses in the world: time [s], position [m], rotation matrices (base to world)."""

    t_s: np.ndarray
    xyz: np.ndarray
    rot: np.ndarray

    @property
    def yaw_rad(self) -> np.ndarray:
        return np.arctan2(self.rot[:, 1, 0], self.rot[:, 0, 0])


@dataclass
class JointSeries:
    """Angle sensors: time [s], boom and bucket angles [rad]."""

    t_s: np.ndarray
    boom_rad: np.ndarray
    bucket_rad: np.ndarray


@dataclass(frozen=True)
class Extrinsic:
    """Pose of a sensor frame in base_link: points ``p_base = rot @ p_sensor + xyz``."""

    frame: str
    xyz: np.ndarray
    rot: np.ndarray


@dataclass
class LogStreams:
    poses: PoseSeries
    joints: JointSeries
    labels_t_s: np.ndarray
    labels_m3: np.ndarray
    label_source: str
    extrinsics: dict[str, Extrinsic]


def _check_time(bag: BagReader, topic: str, t_ns: np.ndarray) -> None:
    back = np.flatnonzero(np.diff(t_ns) < 0)
    if back.size:
        k = int(back[0])
        raise InputError(
            f"bag {bag.path}: topic {topic}: time goes backwards at t={t_ns[k + 1] * 1e-9:.3f} s "
            f"(header stamp {t_ns[k + 1] * 1e-9:.3f} s after {t_ns[k] * 1e-9:.3f} s)"
        )


def read_poses(
    bag: BagReader,
    topic: str,
    *,
    base_frame: str = "base_link",
    lever_arms: dict[str, tuple[float, float, float]] | None = None,
) -> PoseSeries:
    """RTK poses of ``base_frame`` from Odometry or PoseStamped messages.

    An Odometry pose of another frame (its ``child_frame_id``, e.g. a GNSS antenna) is moved to
    ``base_frame`` through that frame's lever arm in ``lever_arms`` (its origin in base_frame [m],
    axes parallel); a frame not listed there is an error. PoseStamped poses are of base_frame.
    """
    msgtype = bag.require(topic, POSE_TYPES)
    lever_arms = lever_arms or {}
    t, xyz, quat = [], [], []
    child = None
    for _, msg in bag.messages(topic, POSE_TYPES):
        pose = msg.pose.pose if msgtype == "nav_msgs/msg/Odometry" else msg.pose
        if msgtype == "nav_msgs/msg/Odometry" and msg.child_frame_id and msg.child_frame_id != child:
            if child is not None:
                raise InputError(f"bag {bag.path}: topic {topic}: pose frame changes from {child!r} to "
                                 f"{msg.child_frame_id!r} at t={stamp_ns(msg.header.stamp) * 1e-9:.3f} s")
            child = msg.child_frame_id
            if child != base_frame and child not in lever_arms:
                raise InputError(
                    f"bag {bag.path}: topic {topic}: poses are of frame {child!r} (child_frame_id), not "
                    f"{base_frame!r}; give its lever arm in the profile (pose_frames: {{{child}: [x, y, z]}})"
                )
        t.append(stamp_ns(msg.header.stamp))
        xyz.append((pose.position.x, pose.position.y, pose.position.z))
        quat.append((pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w))
    if len(t) < 2:
        raise InputError(
            f"bag {bag.path}: topic {topic} has {len(t)} pose message(s); a log needs a pose stream"
        )
    t_ns = np.asarray(t, dtype=np.int64)
    xyz_a, q = np.asarray(xyz, dtype=np.float64), np.asarray(quat, dtype=np.float64)
    bad = np.flatnonzero(~(np.isfinite(xyz_a).all(axis=1) & np.isfinite(q).all(axis=1)))
    if bad.size:
        raise InputError(
            f"bag {bag.path}: topic {topic}: pose is not finite at t={t_ns[bad[0]] * 1e-9:.3f} s"
        )
    norm = np.linalg.norm(q, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > 1e-3)
    if bad.size:
        raise InputError(
            f"bag {bag.path}: topic {topic}: orientation quaternion has norm {norm[bad[0]]:.4f} "
            f"(not a rotation) at t={t_ns[bad[0]] * 1e-9:.3f} s"
        )
    _check_time(bag, topic, t_ns)
    rot = quaternion_to_matrix(q / norm[:, None])
    if child is not None and child != base_frame:
        # The pose frame sits at the lever arm in base_frame: base = pose - R @ arm.
        xyz_a = xyz_a - rot @ np.asarray(lever_arms[child], dtype=np.float64)
    return PoseSeries(t_ns * 1e-9, xyz_a, rot)


def read_joints(
    bag: BagReader,
    topic: str,
    boom: str,
    bucket: str,
    *,
    ranges_rad: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> JointSeries:
    """Boom and bucket angles from JointState messages (by joint name, in any order).

    ``ranges_rad``: the loader model's (boom, bucket) joint stops; an angle past one is refused (angles
    logged in degrees, the wrong joint, or a loader whose linkage is not the model's).
    """
    bag.require(topic, JOINT_TYPES)
    t, a, b = [], [], []
    index: dict[tuple[str, ...], tuple[int, int]] = {}
    for _, msg in bag.messages(topic, JOINT_TYPES):
        names = tuple(msg.name)
        if names not in index:
            if boom not in names or bucket not in names:
                raise InputError(
                    f"bag {bag.path}: topic {topic}: joint state at "
                    f"t={stamp_ns(msg.header.stamp) * 1e-9:.3f} s "
                    f"has joints {list(names)}, the profile needs {boom!r} and {bucket!r}"
                )
            index[names] = (names.index(boom), names.index(bucket))
        i, j = index[names]
        t.append(stamp_ns(msg.header.stamp))
        a.append(msg.position[i])
        b.append(msg.position[j])
    if len(t) < 2:
        raise InputError(
            f"bag {bag.path}: topic {topic} has {len(t)} joint state(s); a log needs the angle sensors"
        )
    t_ns = np.asarray(t, dtype=np.int64)
    a_arr, b_arr = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    bad = np.flatnonzero(~(np.isfinite(a_arr) & np.isfinite(b_arr)))
    if bad.size:
        raise InputError(
            f"bag {bag.path}: topic {topic}: angle is not finite at t={t_ns[bad[0]] * 1e-9:.3f} s"
        )
    for name, values, (lo, hi) in zip((boom, bucket), (a_arr, b_arr), ranges_rad or (), strict=False):
        out = np.flatnonzero((values < lo) | (values > hi))
        if out.size:
            k = int(out[0])
            raise InputError(
                f"bag {bag.path}: topic {topic}: joint {name!r} reads {values[k]:.3f} rad at "
                f"t={t_ns[k] * 1e-9:.3f} s, outside the loader model's range [{lo:.2f}, {hi:.2f}] rad "
                f"(angles logged in degrees? JointState positions are radians; or not this loader's linkage)"
            )
    _check_time(bag, topic, t_ns)
    return JointSeries(t_ns * 1e-9, a_arr, b_arr)


def read_labels(bag: BagReader, profile: LogProfile) -> tuple[np.ndarray, np.ndarray, str]:
    """Volume labels ``(time [s], volume [m^3], source)`` from the label topic or the sidecar CSV."""
    csv_path = profile.resolve(profile.labels_csv, bag.path)
    if profile.volume_topic is not None and bag.has(profile.volume_topic):
        t, v = [], []
        for t_ns, msg in bag.messages(profile.volume_topic, LABEL_TYPES):
            t.append(t_ns * 1e-9)
            v.append(float(msg.data))
        return np.asarray(t, dtype=np.float64), np.asarray(v, dtype=np.float64), profile.volume_topic
    if csv_path is None:
        if profile.volume_topic is not None:
            # Missing topic and no CSV: the same message as any missing topic, listing the topics.
            bag.require(profile.volume_topic, LABEL_TYPES)
        return np.zeros(0), np.zeros(0), "none"
    t, v = [], []
    try:
        with csv_path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames is None or not {"time_s", "volume_m3"} <= set(reader.fieldnames):
                raise InputError(
                    f"labels {csv_path}: needs columns time_s, volume_m3; has {reader.fieldnames}"
                )
            for line, row in enumerate(reader, start=2):
                try:
                    t.append(float(row["time_s"]))
                    v.append(float(row["volume_m3"]))
                except (TypeError, ValueError):
                    raise InputError(f"labels {csv_path}: line {line}: not a number: {row}") from None
    except OSError as err:
        raise InputError(f"labels {csv_path}: cannot read it ({err.strerror})") from None
    return np.asarray(t), np.asarray(v), str(csv_path)


def _compose(chain: list[Extrinsic]) -> tuple[np.ndarray, np.ndarray]:
    rot, xyz = np.eye(3), np.zeros(3)
    for e in chain:  # base -> ... -> frame
        xyz = xyz + rot @ e.xyz
        rot = rot @ e.rot
    return xyz, rot


def _check_extrinsic(e: Extrinsic, source: str) -> Extrinsic:
    if not (np.isfinite(e.xyz).all() and np.isfinite(e.rot).all()):
        raise InputError(f"{source}: extrinsic of {e.frame} is not finite")
    dist = float(np.linalg.norm(e.xyz))
    if dist > MAX_MOUNT_DISTANCE_M:
        raise InputError(
            f"{source}: calibration of {e.frame} does not fit: it puts the sensor {dist:.1f} m from "
            f"the rear axle (a loader's sensors are within {MAX_MOUNT_DISTANCE_M:.0f} m)"
        )
    return e


def read_extrinsics(bag: BagReader, profile: LogProfile) -> dict[str, Extrinsic]:
    """base_link -> LiDAR frame transforms, from the calibration YAML or from /tf_static (chains allowed)."""
    frames = [lidar.frame for lidar in profile.lidars]
    calib = profile.resolve(profile.calibration, bag.path)
    edges: dict[str, tuple[str, Extrinsic]] = {}  # child -> (parent, transform)
    if calib is not None:
        source = f"calibration {calib}"
        try:
            data = yaml.safe_load(calib.read_text())
        except OSError as err:
            raise InputError(f"{source}: cannot read it ({err.strerror})") from None
        except yaml.YAMLError as err:
            raise InputError(f"{source}: not valid YAML ({err})") from None
        table = (data or {}).get("frames") if isinstance(data, dict) else None
        if not isinstance(table, dict):
            raise InputError(f"{source}: needs a 'frames' mapping of frame -> {{xyz, rpy_deg}}")
        for name, entry in table.items():
            try:
                xyz = np.asarray(entry["xyz"], dtype=np.float64).reshape(3)
                rpy = np.deg2rad(np.asarray(entry.get("rpy_deg", [0, 0, 0]), dtype=np.float64).reshape(3))
            except (TypeError, KeyError, ValueError):
                raise InputError(
                    f"{source}: frame {name}: needs xyz [3 numbers] and rpy_deg [3 numbers]"
                ) from None
            parent = entry.get("parent", profile.base_frame)
            edges[str(name)] = (parent, Extrinsic(str(name), xyz, rotation_matrices(*rpy[::-1])))
    else:
        topic = profile.tf_static_topic
        source = f"bag {bag.path}: topic {topic}"
        bag.require(topic, TF_TYPES)
        for t_ns, msg in bag.messages(topic, TF_TYPES):
            for tf in msg.transforms:
                q = np.array(
                    [
                        tf.transform.rotation.x,
                        tf.transform.rotation.y,
                        tf.transform.rotation.z,
                        tf.transform.rotation.w,
                    ]
                )
                norm = float(np.linalg.norm(q))
                if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
                    raise InputError(
                        f"{source}: calibration of {tf.child_frame_id} does not fit: its rotation "
                        f"quaternion has norm {norm:.4f} at t={t_ns * 1e-9:.3f} s"
                    )
                tr = tf.transform.translation
                edges[tf.child_frame_id] = (
                    tf.header.frame_id,
                    Extrinsic(
                        tf.child_frame_id, np.array([tr.x, tr.y, tr.z]), quaternion_to_matrix(q / norm)
                    ),
                )
    out = {}
    for frame in frames:
        chain, node, seen = [], frame, set()
        while node != profile.base_frame:
            if node not in edges or node in seen:
                have = ", ".join(sorted(edges)) or "none"
                raise InputError(
                    f"{source}: no transform from {profile.base_frame} to {frame} (frames given: {have})"
                )
            seen.add(node)
            parent, e = edges[node]
            chain.append(e)
            node = parent
        xyz, rot = _compose(chain[::-1])
        out[frame] = _check_extrinsic(Extrinsic(frame, xyz, rot), source)
    return out


def read_streams(
    bag: BagReader,
    profile: LogProfile,
    *,
    joint_ranges_rad: tuple[tuple[float, float], tuple[float, float]] | None = None,
) -> LogStreams:
    """Poses, angles, labels and extrinsics of one bag, checked (see the module docstring);
    ``joint_ranges_rad`` as in :func:`read_joints`."""
    for lidar in profile.lidars:
        bag.require(lidar.topic, ("sensor_msgs/msg/PointCloud2",))
    # One pass over the bag for all the small streams (each alone would read every chunk again).
    bag.prefetch([profile.pose_topic, profile.joints_topic, profile.volume_topic or ""])
    poses = read_poses(bag, profile.pose_topic, base_frame=profile.base_frame, lever_arms=profile.pose_frames)
    joints = read_joints(
        bag, profile.joints_topic, profile.boom_joint, profile.bucket_joint, ranges_rad=joint_ranges_rad
    )
    labels_t, labels_v, label_source = read_labels(bag, profile)
    extrinsics = read_extrinsics(bag, profile)
    return LogStreams(poses, joints, labels_t, labels_v, label_source, extrinsics)


def labels_path_hint(bag: Path) -> Path:
    """The conventional sidecar label CSV beside a bag."""
    return bag.with_name(bag.name + ".labels.csv")
