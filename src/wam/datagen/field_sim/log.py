"""Simulated loader logs: a scoop simulator drives the loader; its sensors are written as a ROS2 bag.

What is recorded, per loading event (message types as on the real loader):

- ``/rtk/odom`` nav_msgs/msg/Odometry of base_link (rear-axle centre) in ``map``, 20 Hz, RTK errors;
- ``/loader/joint_states`` sensor_msgs/msg/JointState ``boom``, ``bucket`` [rad], 20 Hz, noise and
  quantisation;
- three sensor_msgs/msg/PointCloud2 LiDAR topics, organized clouds (rings x columns, NaN where no
  return) with x, y, z, intensity (float32) and ring (uint16), padded to 32-byte points. Keyframe
  scans are logged, taken while the loader stands at the approach start and at the retreat position,
  as the onboard keyframe extractor publishes them; with ``cloud_rate_hz`` every LiDAR also scans at
  that rate all the time (a continuous log, as a plain recorder writes it);
- ``/loader/scoop_volume`` std_msgs/msg/Float64 [m^3], the camera's noisy estimate after each scoop
  (missing for some scoops, as a failed estimate is);
- ``/tf_static`` tf2_msgs/msg/TFMessage, base_link to each LiDAR.

The ground truth is written beside the bag (``<bag>.truth.npz``): per event the true pre- and
post-scoop heights on a world-aligned window, the true volume and the label, the true bucket path
and the event's times.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import numpy as np

from wam.datagen.field_sim.lidar import LidarSpec, cast_rays, default_lidars
from wam.datagen.field_sim.motion import (
    MotionOptions,
    StateKeys,
    reachable_path,
    retreat_states,
    scoop_states,
)
from wam.datagen.field_sim.sensors import AngleSensorModel, RtkModel, VolumeLabelModel
from wam.errors import InputError
from wam.geometry.grid import HeightGrid
from wam.geometry.linkage import LoaderKinematics
from wam.geometry.rotation import quaternion_from_rpy, rotation_matrices
from wam.geometry.trajectory import BucketTrajectory
from wam.io.ros.bag import BagWriter, time_msg
from wam.io.ros.pointcloud2 import make_pointcloud2
from wam.progress import progress_bar

__all__ = ["FieldSimOptions", "Scoop", "ScoopSource", "simulate_field_log", "truth_path"]

TRUTH_WINDOW_M = 24.0


@dataclass
class Scoop:
    """One simulated scoop: world heights before and after, the bucket path and the loaded volume."""

    pre: HeightGrid
    post: HeightGrid
    trajectory: BucketTrajectory
    volume_m3: float


class ScoopSource(Protocol):
    """Anything that scoops a terrain: a height-field simulator with a loader policy."""

    def next_scoop(self) -> Scoop: ...


@dataclass
class FieldSimOptions:
    """Sensors, their error models and the work cycle of a simulated log."""

    lidars: tuple[LidarSpec, ...] = field(default_factory=default_lidars)
    rtk: RtkModel = field(default_factory=RtkModel)
    angles: AngleSensorModel = field(default_factory=AngleSensorModel)
    labels: VolumeLabelModel = field(default_factory=VolumeLabelModel)
    motion: MotionOptions = field(default_factory=MotionOptions)
    pose_rate_hz: float = 20.0
    joint_rate_hz: float = 20.0
    # Scans per second of every LiDAR all the time, besides the keyframe scans (None: keyframes only).
    cloud_rate_hz: float | None = None
    storage: str = "mcap"
    pose_topic: str = "/rtk/odom"
    joints_topic: str = "/loader/joint_states"
    volume_topic: str = "/loader/scoop_volume"
    kinematics: dict[str, float] = field(default_factory=dict)


def truth_path(bag: str | Path) -> Path:
    """Where the ground truth of a simulated bag lies: ``<bag>.truth.npz`` beside it."""
    bag = Path(bag)
    return bag.with_name(bag.name + ".truth.npz")


def _window(grid: HeightGrid, centre_xy: np.ndarray, size_m: float) -> HeightGrid:
    """A world-aligned crop of ``size_m`` around ``centre_xy`` (cells outside the grid are NaN)."""
    res = grid.resolution_m
    n = round(size_m / res)
    i0 = int(np.floor((centre_xy[0] - grid.x0_m) / res)) - n // 2
    j0 = int(np.floor((centre_xy[1] - grid.y0_m) / res)) - n // 2
    out = np.full((n, n), np.nan)
    nx, ny = grid.shape
    a0, a1 = max(i0, 0), min(i0 + n, nx)
    b0, b1 = max(j0, 0), min(j0 + n, ny)
    if a1 > a0 and b1 > b0:
        out[a0 - i0 : a1 - i0, b0 - j0 : b1 - j0] = grid.z[a0:a1, b0:b1]
    return HeightGrid(out, grid.x0_m + i0 * res, grid.y0_m + j0 * res, res)


class _Recorder:
    """Collects one event's messages, then writes them to the bag in time order."""

    def __init__(self, writer: BagWriter):
        self.writer = writer
        self.buffer: list[tuple[int, str, object]] = []

    def add(self, t_s: float, topic: str, msg) -> None:
        self.buffer.append((round(t_s * 1e9), topic, msg))

    def flush(self) -> None:
        self.buffer.sort(key=lambda item: item[0])
        for t_ns, topic, msg in self.buffer:
            self.writer.write(topic, t_ns, msg)
        self.buffer.clear()


def _bucket_box(kin: LoaderKinematics, state: StateKeys, k: int):
    fk = kin.forward(state.boom_rad[k : k + 1], state.bucket_rad[k : k + 1])
    lo, hi = kin.bucket_box()
    r_base = rotation_matrices(state.yaw_rad[k], 0.0, 0.0)
    r_bucket = r_base @ fk["bucket_rot"][0]
    centre = state.base_xyz[k] + r_base @ (fk["pin"][0] + fk["bucket_rot"][0] @ (0.5 * (lo + hi)))
    return centre, r_bucket, 0.5 * (hi - lo)


def _scan(
    lidar: LidarSpec,
    terrain: HeightGrid,
    state: StateKeys,
    k: int,
    kin: LoaderKinematics,
    rng: np.random.Generator,
    t_s: float,
):
    """One organized PointCloud2 of ``lidar`` from the loader state ``k``."""
    r_base = rotation_matrices(state.yaw_rad[k], 0.0, 0.0)
    r_mount = rotation_matrices(*lidar.rpy_rad[::-1])
    dirs_s = lidar.beam_directions()
    origin = state.base_xyz[k] + r_base @ np.asarray(lidar.xyz_m)
    dirs_w = dirs_s @ (r_base @ r_mount).T
    ranges = cast_rays(
        terrain, origin, dirs_w, max_range_m=lidar.max_range_m, boxes=[_bucket_box(kin, state, k)]
    )
    hit = np.isfinite(ranges) & (rng.random(ranges.size) >= lidar.dropout)
    r = np.where(hit, ranges + rng.normal(0.0, lidar.range_noise_m, ranges.size), np.nan)
    pts = dirs_s * r[:, None]
    # Intensity falls with range; its exact law does not matter to the converter.
    intensity = np.where(hit, 100.0 / (1.0 + 0.05 * np.nan_to_num(r)), np.nan)
    ring = np.repeat(np.arange(lidar.rings, dtype=np.uint16), lidar.columns)
    return make_pointcloud2(
        {
            "x": pts[:, 0].astype(np.float32),
            "y": pts[:, 1].astype(np.float32),
            "z": pts[:, 2].astype(np.float32),
            "intensity": intensity.astype(np.float32),
            "ring": ring,
        },
        frame_id=lidar.name,
        stamp_ns=round(t_s * 1e9),
        height=lidar.rings,
        point_step=32,
        is_dense=False,
    )


def _odometry(types, t_s: float, xyz: np.ndarray, yaw: float):
    Header = types["std_msgs/msg/Header"]
    g = "geometry_msgs/msg/"
    q = quaternion_from_rpy(0.0, 0.0, yaw)
    pose = types[g + "Pose"](
        position=types[g + "Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
        orientation=types[g + "Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )
    cov = np.zeros(36)
    cov[[0, 7]] = 0.01**2
    cov[14] = 0.015**2
    cov[35] = np.deg2rad(0.1) ** 2
    zero3 = types[g + "Vector3"](x=0.0, y=0.0, z=0.0)
    return types["nav_msgs/msg/Odometry"](
        header=Header(stamp=time_msg(round(t_s * 1e9)), frame_id="map"),
        child_frame_id="base_link",
        pose=types[g + "PoseWithCovariance"](pose=pose, covariance=cov),
        twist=types[g + "TwistWithCovariance"](
            twist=types[g + "Twist"](linear=zero3, angular=zero3), covariance=np.zeros(36)
        ),
    )


def _joint_state(types, t_s: float, boom: float, bucket: float):
    return types["sensor_msgs/msg/JointState"](
        header=types["std_msgs/msg/Header"](stamp=time_msg(round(t_s * 1e9)), frame_id=""),
        name=["boom", "bucket"],
        position=np.array([boom, bucket]),
        velocity=np.zeros(0),
        effort=np.zeros(0),
    )


def _tf_static(types, lidars: tuple[LidarSpec, ...]):
    g = "geometry_msgs/msg/"
    transforms = []
    for lidar in lidars:
        q = quaternion_from_rpy(*lidar.rpy_rad)
        transforms.append(
            types[g + "TransformStamped"](
                header=types["std_msgs/msg/Header"](stamp=time_msg(0), frame_id="base_link"),
                child_frame_id=lidar.name,
                transform=types[g + "Transform"](
                    translation=types[g + "Vector3"](x=lidar.xyz_m[0], y=lidar.xyz_m[1], z=lidar.xyz_m[2]),
                    rotation=types[g + "Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
                ),
            )
        )
    return types["tf2_msgs/msg/TFMessage"](transforms=transforms)


def _transit(prev: StateKeys | None, first: StateKeys, t0: float, options: MotionOptions) -> StateKeys:
    """From the last retreat state to the next approach start: raise and dump, then drive and lower."""
    if prev is None:
        # The log starts with the loader driving in to its first approach start.
        back = -options.start_run_m * np.array([np.cos(first.yaw_rad[0]), np.sin(first.yaw_rad[0]), 0.0])
        start = first.single(0, t0)
        start.base_xyz = start.base_xyz + back
        arrive = first.single(0, t0 + options.start_run_m / 1.0)
        return StateKeys.concat([start, arrive])
    a = prev.single(len(prev.t_s) - 1, t0)
    mid_xyz = 0.5 * (a.base_xyz[0] + first.base_xyz[0])
    yaw0, yaw1 = float(a.yaw_rad[0]), float(first.yaw_rad[0])
    yaw1 = yaw0 + (yaw1 - yaw0 + np.pi) % (2 * np.pi) - np.pi
    t = t0 + np.array([0.0, 0.5, 0.8]) * options.transit_s
    return StateKeys(
        np.concatenate([t, [t0 + options.transit_s]]),
        np.stack([a.base_xyz[0], mid_xyz, mid_xyz, first.base_xyz[0]]),
        np.array([yaw0, 0.5 * (yaw0 + yaw1), 0.5 * (yaw0 + yaw1), yaw1]),
        np.array([a.boom_rad[0], options.dump_boom_rad, options.dump_boom_rad, first.boom_rad[0]]),
        np.array([a.bucket_rad[0], options.dump_bucket_rad, options.dump_bucket_rad, first.bucket_rad[0]]),
    )


def simulate_field_log(
    out: str | Path,
    source: ScoopSource,
    *,
    events: int,
    seed: int,
    options: FieldSimOptions | None = None,
    progress: bool | None = None,
    on_event: Callable[[int, Scoop], None] | None = None,
) -> Path:
    """Simulate ``events`` loading events and write them as a ROS2 bag at ``out``, truth beside it.

    The bag and its truth appear only when complete: both are written under a temporary name in the
    same directory and renamed at the end (a failure leaves nothing behind).

    Returns:
        The bag path.

    Raises:
        InputError: ``out`` (or its truth file) exists already, or ``events < 1``.
    """
    options = options or FieldSimOptions()
    out = Path(out)
    if events < 1:
        raise InputError(f"field log {out}: --events must be at least 1, got {events}")
    if out.exists() or truth_path(out).exists():
        raise InputError(
            f"field log {out}: exists already, not overwriting (remove it or pick another --out)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    kin = LoaderKinematics.from_profile(options.kinematics, source="field simulation options")
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp_bag = tmp_dir / "bag"
    mo = options.motion
    truth: dict[str, list] = {
        k: []
        for k in (
            "pre",
            "post",
            "x0_m",
            "y0_m",
            "volume_m3",
            "label_m3",
            "label_sigma_m3",
            "t_pre0",
            "t_pre1",
            "t_scoop0",
            "t_scoop1",
            "t_post0",
            "t_post1",
            "t_label",
            "traj_t",
            "traj_lip",
            "traj_heading",
            "traj_pitch",
            "traj_phase",
            "traj_event",
        )
    }
    show = progress if progress is not None else None
    try:
        with BagWriter(tmp_bag, storage=options.storage) as bag:
            types = bag.types
            rec = _Recorder(bag)
            rec.add(0.0, "/tf_static", _tf_static(types, options.lidars))
            prev: StateKeys | None = None
            t = 0.0
            for e in progress_bar(
                range(events),
                desc="simulating field log",
                unit="event",
                disable=(not show) if show is not None else None,
            ):
                scoop = source.next_scoop()
                # The loader's own path (its boom's reach), also the truth's.
                path = reachable_path(scoop.trajectory, kin, scoop.pre, options=mo)
                scoop = replace(scoop, trajectory=path)
                first = scoop_states(scoop.trajectory, kin, scoop.pre, 0.0, options=mo)
                transit = _transit(prev, first, t, mo)
                t_pre0 = float(transit.t_s[-1])
                pre_dwell = StateKeys.concat([first.single(0, t_pre0), first.single(0, t_pre0 + mo.dwell_s)])
                t_scoop0 = t_pre0 + mo.dwell_s
                scoop_keys = scoop_states(scoop.trajectory, kin, scoop.pre, t_scoop0, options=mo)
                t_scoop1 = float(scoop_keys.t_s[-1])
                retreat = retreat_states(scoop_keys, t_scoop1, options=mo, terrain=scoop.post)
                t_post0 = float(retreat.t_s[-1])
                post_dwell = retreat.single(len(retreat.t_s) - 1, t_post0 + mo.dwell_s)
                keys = StateKeys.concat([transit, pre_dwell, scoop_keys, retreat, post_dwell])
                t_end = t_post0 + mo.dwell_s
                # Continuous channels, sampled on their own clocks with their own errors.
                tp = np.arange(np.ceil(t * options.pose_rate_hz), np.ceil(t_end * options.pose_rate_hz)) / (
                    options.pose_rate_hz
                )
                sp = keys.at(tp)
                err = options.rtk.errors(tp, rng)
                for k in range(tp.size):
                    rec.add(
                        tp[k],
                        options.pose_topic,
                        _odometry(
                            types, tp[k], sp.base_xyz[k] + err[k, :3], float(sp.yaw_rad[k] + err[k, 3])
                        ),
                    )
                tj = np.arange(np.ceil(t * options.joint_rate_hz), np.ceil(t_end * options.joint_rate_hz)) / (
                    options.joint_rate_hz
                )
                sj = keys.at(tj)
                boom = options.angles.measure(sj.boom_rad, rng)
                bucket = options.angles.measure(sj.bucket_rad, rng)
                for k in range(tj.size):
                    rec.add(tj[k], options.joints_topic, _joint_state(types, tj[k], boom[k], bucket[k]))
                # Keyframe scans: pre-scoop terrain while driving in and standing, post-scoop terrain
                # while reversing and standing.
                scans = [(t_pre0 + off, scoop.pre) for off in mo.pre_scans_s]
                scans += [(t_scoop1 + off, scoop.post) for off in mo.post_scans_s]
                if options.cloud_rate_hz:
                    # A continuous log: the terrain is the pre-scoop one until the scoop ends.
                    rate = options.cloud_rate_hz
                    tc = np.arange(np.ceil(t * rate), np.ceil(t_end * rate)) / rate
                    scans += [(float(x), scoop.pre if x < t_scoop1 else scoop.post) for x in tc]
                    scans.sort(key=lambda item: item[0])
                for ts, terrain in scans:
                    state = keys.at(np.array([ts]))
                    for lidar in options.lidars:
                        rec.add(ts, lidar.topic, _scan(lidar, terrain, state, 0, kin, rng, ts))
                label = options.labels.label(scoop.volume_m3, rng)
                t_label = t_post0 + mo.label_delay_s
                if label is not None:
                    rec.add(t_label, options.volume_topic, types["std_msgs/msg/Float64"](data=float(label)))
                rec.flush()
                # Ground truth, on a world-aligned window around the scoop.
                centre = scoop.trajectory.lip_xyz[0, :2] + 3.0 * np.array(
                    [np.cos(scoop.trajectory.heading_rad[0]), np.sin(scoop.trajectory.heading_rad[0])]
                )
                pre_w, post_w = (
                    _window(scoop.pre, centre, TRUTH_WINDOW_M),
                    _window(scoop.post, centre, TRUTH_WINDOW_M),
                )
                truth["pre"].append(pre_w.z.astype(np.float32))
                truth["post"].append(post_w.z.astype(np.float32))
                truth["x0_m"].append(pre_w.x0_m)
                truth["y0_m"].append(pre_w.y0_m)
                truth["volume_m3"].append(scoop.volume_m3)
                truth["label_m3"].append(np.nan if label is None else label)
                truth["label_sigma_m3"].append(options.labels.sigma_m3(scoop.volume_m3))
                for name, value in (
                    ("t_pre0", t_pre0),
                    ("t_pre1", t_pre0 + mo.dwell_s),
                    ("t_scoop0", t_scoop0),
                    ("t_scoop1", t_scoop1),
                    ("t_post0", t_post0),
                    ("t_post1", t_end),
                    ("t_label", t_label),
                ):
                    truth[name].append(value)
                tr = scoop.trajectory
                truth["traj_t"].append(t_scoop0 + tr.t_s - tr.t_s[0])
                truth["traj_lip"].append(tr.lip_xyz)
                truth["traj_heading"].append(tr.heading_rad)
                truth["traj_pitch"].append(tr.pitch_rad)
                truth["traj_phase"].append(tr.phase)
                truth["traj_event"].append(np.full(len(tr), e, dtype=np.int32))
                if on_event is not None:
                    on_event(e, scoop)
                prev = StateKeys.concat([retreat, post_dwell])
                t = t_end
        arrays = {
            k: (np.concatenate(v) if k.startswith("traj_") else np.asarray(v)) for k, v in truth.items()
        }
        arrays["resolution_m"] = np.asarray(scoop.pre.resolution_m)
        arrays["seed"] = np.asarray(seed)
        tmp_truth = tmp_dir / "truth.npz"
        np.savez_compressed(tmp_truth, **arrays)
        os.replace(tmp_bag, out)
        os.replace(tmp_truth, truth_path(out))
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)
    return out
