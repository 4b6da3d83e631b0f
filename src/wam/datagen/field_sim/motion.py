"""The simulated loader's motion: base pose and boom/bucket angles over a log of scoops.

Each scoop's bucket path (from the height-field simulator) is turned into loader states by the
closed-form inverse kinematics of :class:`wam.geometry.linkage.LoaderKinematics`: the lip
height and pitch fix the two angles, and the base sits behind the lip by the linkage's reach. The
loader is taken to stand level (zero pitch and roll) on the ground under its rear axle.

One loading event is, in time order: a dwell at the approach start (pre-scoop keyframe scans), the
scoop (approach, cut, curl, lift), a retreat in reverse with the bucket lowered to carry, a dwell at
the retreat position (post-scoop scans, the camera's volume estimate), and a transit (dump, drive to
the next approach start). States in between keyframes are linear interpolations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wam.datagen.field_sim.lidar import surface_height
from wam.geometry.grid import HeightGrid
from wam.geometry.linkage import LoaderKinematics
from wam.geometry.trajectory import BucketTrajectory

__all__ = ["EventTimes", "MotionOptions", "StateKeys", "scoop_states"]


@dataclass(frozen=True)
class MotionOptions:
    """Timing and posture of the simulated work cycle (SI)."""

    axle_height_m: float = 0.80
    dwell_s: float = 1.2
    retreat_m: float = 5.0
    retreat_speed_mps: float = 1.5
    carry_boom_rad: float = float(np.deg2rad(-30.0))
    dump_boom_rad: float = float(np.deg2rad(30.0))
    dump_bucket_rad: float = float(np.deg2rad(-20.0))
    transit_s: float = 8.0
    # Keyframe scans: before the pre-scoop dwell ends (during the last metres of the drive in, so
    # the ring patterns of the scans interleave) and from the retreat's start (while reversing).
    pre_scans_s: tuple[float, ...] = (-3.0, -2.0, -1.0, 0.6)
    post_scans_s: tuple[float, ...] = (1.5, 2.5, 3.5, 4.6)
    start_run_m: float = 4.0
    label_delay_s: float = 0.6


@dataclass
class StateKeys:
    """Loader state keyframes: time [s], base position (world, m), heading, boom and bucket [rad]."""

    t_s: np.ndarray
    base_xyz: np.ndarray
    yaw_rad: np.ndarray
    boom_rad: np.ndarray
    bucket_rad: np.ndarray

    @staticmethod
    def concat(parts: list[StateKeys]) -> StateKeys:
        return StateKeys(
            *(
                np.concatenate([getattr(p, f) for p in parts])
                for f in ("t_s", "base_xyz", "yaw_rad", "boom_rad", "bucket_rad")
            )
        )

    def at(self, t_s: np.ndarray) -> StateKeys:
        """States at times ``t_s`` by linear interpolation (heading unwrapped first)."""
        t = np.asarray(t_s, dtype=np.float64)
        yaw = np.unwrap(self.yaw_rad)
        return StateKeys(
            t.copy(),
            np.stack([np.interp(t, self.t_s, self.base_xyz[:, k]) for k in range(3)], axis=1),
            np.interp(t, self.t_s, yaw),
            np.interp(t, self.t_s, self.boom_rad),
            np.interp(t, self.t_s, self.bucket_rad),
        )

    def single(self, k: int, t_s: float) -> StateKeys:
        return StateKeys(
            np.array([t_s]),
            self.base_xyz[k : k + 1].copy(),
            self.yaw_rad[k : k + 1].copy(),
            self.boom_rad[k : k + 1].copy(),
            self.bucket_rad[k : k + 1].copy(),
        )


@dataclass(frozen=True)
class EventTimes:
    """Times [s] of one simulated loading event in the log's clock."""

    pre_dwell: tuple[float, float]
    scoop: tuple[float, float]
    post_dwell: tuple[float, float]
    label_t_s: float


def scoop_states(
    traj: BucketTrajectory, kin: LoaderKinematics, terrain: HeightGrid, t0_s: float, *, options: MotionOptions
) -> StateKeys:
    """Loader states that put the lip along ``traj`` (times shifted to start at ``t0_s``)."""
    heading = np.unwrap(traj.heading_rad)
    fwd = np.stack([np.cos(heading), np.sin(heading)], axis=1)
    lip = traj.lip_xyz
    base_xy = lip[:, :2] - 6.0 * fwd
    for _ in range(3):  # the ground under the axle depends on where the base ends up
        base_z = surface_height(terrain, base_xy[:, 0], base_xy[:, 1]) + options.axle_height_m
        ik = kin.inverse(np.zeros(len(traj)), lip[:, 2] - base_z, traj.pitch_rad)
        base_xy = lip[:, :2] - ik["reach_m"][:, None] * fwd
    base = np.column_stack([base_xy, base_z])
    # A loader's joints stop at their range: a lift the scoop source draws higher than the boom
    # reaches ends at the stop (the angle sensors never read past it, as on the machine).
    boom_lo, boom_hi = kin.model.joint("boom").range
    bucket_lo, bucket_hi = kin.model.joint("bucket").range
    boom = np.clip(ik["boom"], boom_lo, boom_hi)
    bucket = np.clip(ik["bucket"], bucket_lo, bucket_hi)
    return StateKeys(t0_s + traj.t_s - traj.t_s[0], base, heading, boom, bucket)


def retreat_states(last: StateKeys, t0_s: float, *, options: MotionOptions, terrain: HeightGrid) -> StateKeys:
    """Reverse along the heading by ``retreat_m`` while lowering the bucket to carry; then stand."""
    yaw = float(last.yaw_rad[-1])
    back = -np.array([np.cos(yaw), np.sin(yaw)])
    start = last.base_xyz[-1]
    end_xy = start[:2] + options.retreat_m * back
    end_z = (
        float(surface_height(terrain, np.array([end_xy[0]]), np.array([end_xy[1]]))[0])
        + options.axle_height_m
    )
    end = np.array([end_xy[0], end_xy[1], end_z])
    pause = 0.5  # the operator settles the bucket before reversing
    drive = options.retreat_m / options.retreat_speed_mps
    t = np.array([t0_s, t0_s + pause, t0_s + pause + drive])
    return StateKeys(
        t,
        np.stack([start, start, end]),
        np.full(3, yaw),
        np.array([last.boom_rad[-1], last.boom_rad[-1], options.carry_boom_rad]),
        np.full(3, last.bucket_rad[-1]),
    )
