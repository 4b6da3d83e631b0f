"""Loader logs (ROS2 bags) to a sample store: one loading event, one episode.

Per bag: read and check the small streams (poses, angles, labels, extrinsics), segment the log
into loading events, then stream the LiDAR topics once, keeping only the keyframe scans of each
event's dwells, transformed to the world and self-filtered. When an event's scans are in, build its
pre- and post-scoop height maps (post ICP-aligned to pre), its bucket trajectory from the angle
sensors through the loader's kinematic model, and hand them to :func:`wam.adapters.core.make_sample`.

Each event is its own episode (grouping unit), so the store's splits are event-disjoint. An event
that cannot be converted is skipped with its reason in the report; an event without a label is kept
with ``volume_valid = 0``. A fatal error (bad bag, bad calibration) removes the store this run
created: there is never a half-written store. A run that was killed leaves a valid store of the
events committed so far; the same command resumes it (those events are kept, the others converted
as an uninterrupted run would have).

A bag whose MCAP file was cut off (a recorder killed mid-write) is refused, or with ``salvage`` read
up to its last complete chunk: the events that end before the cut are converted as from the whole
bag, the ones the cut runs through are skipped ("cut off"), and the report says what was dropped.
"""

from __future__ import annotations

import bisect
import shutil
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import wam
from wam.adapters.core import make_sample, stack_samples
from wam.adapters.field.heightmap import (
    align_post_to_pre,
    apply_transform,
    grid_points,
    keyframe_points,
    points_to_world,
    sensor_pose,
    window_masks,
    window_spec,
)
from wam.adapters.field.profile import LogProfile, load_profile
from wam.adapters.field.segment import LoadingEvent, find_events, signed_speed
from wam.adapters.field.streams import LogStreams, read_streams
from wam.adapters.report import ConversionReport, ReportTerms
from wam.errors import InputError, StoreError
from wam.geometry.bucket import Bucket
from wam.geometry.grid import GridSpec
from wam.geometry.linkage import LoaderKinematics
from wam.geometry.roi import roi_spec
from wam.geometry.rotation import matrix_to_rpy, rotation_matrices
from wam.geometry.trajectory import PHASE_APPROACH, PHASE_CURL, PHASE_CUT, PHASE_LIFT, BucketTrajectory
from wam.io.ros.bag import BagReader, stamp_ns
from wam.io.ros.pointcloud2 import read_points
from wam.progress import progress_bar
from wam.schemas.invariants import VOLUME_CAPACITY_FACTOR
from wam.schemas.store import SampleStore, StoreWriter, sample_chunk_length

__all__ = ["EventRecord", "LogClock", "convert_field_logs", "event_heightmaps"]

# Distance ahead of the first lip position to the centre of the gridded window [m]: the scoop
# happens ahead of the lip, and the local ROI spans x in [-1, L - 1] from it.
WINDOW_AHEAD_M = 4.0
# Lip below the pre-scoop surface by this much: the bucket is cutting [m].
CUT_DEPTH_M = 0.05
MIN_RANGE_M = 0.5
# Longest delay from a cloud's header stamp to its receive time in the bag [s]; a scan that arrives
# later than this after its stamp is not used.
CLOUD_LATENCY_S = 1.0
# A log whose first pose is this far from its frame's zero gets a world origin (float32 spacing is
# 0.5 mm below 4,096 m), the first pose rounded to a multiple of WORLD_ORIGIN_STEP_M [m].
WORLD_ORIGIN_FAR_M = 4_000.0
WORLD_ORIGIN_STEP_M = 1_000.0
# Longest time a converted event waits in the writer's buffer before it is committed [s].
COMMIT_INTERVAL_S = 30.0


@dataclass
class EventRecord:
    """One loading event of the report."""

    bag: str
    index: int
    t_start_s: float
    t_end_s: float
    status: str  # "converted" or "skipped"
    reason: str = ""
    episode: int | None = None
    volume_m3: float | None = None
    volume_valid: bool = False
    pre_points: int = 0
    post_points: int = 0
    icp: str = ""
    icp_used: bool = False
    # RMS point-to-plane residual outside the sweep, post to pre, without / with the ICP correction [m].
    icp_residual_before_m: float | None = None
    icp_residual_after_m: float | None = None
    valid_cells: int = 0

    def where(self) -> str:
        return f"{Path(self.bag).name} event {self.index} [{self.t_start_s:.1f} s, {self.t_end_s:.1f} s]"


# A field-log conversion's report, one record per loading event of each bag.
REPORT_TERMS = ReportTerms(source="bag", record="loading event", sources_key="bags", records_key="events",
                           optional_label=True, partial_sources=True)


@dataclass
class _Pending:
    """An event waiting for its keyframe scans."""

    event: LoadingEvent
    record: EventRecord
    label: float | None
    pre: list[np.ndarray] = field(default_factory=list)
    post: list[np.ndarray] = field(default_factory=list)
    pre_by_lidar: dict[str, list[np.ndarray]] = field(default_factory=dict)
    empty: list[str] = field(default_factory=list)
    gap: str = ""
    # Where the bag's salvaged part ends inside the event's keyframes, or inside its label window.
    cut: str = ""
    cut_label: str = ""
    spec: GridSpec | None = None


class _InFlight:
    """Events being built, on ``workers`` threads, and committed in event order.

    Building an event (ICP, gridding, the sample) runs while the stream goes on decoding the next
    events' clouds; numpy, scipy and open3d release the GIL in their inner loops. Commits stay in
    event order, so episode ids and bytes are those of a run on one thread. At most
    ``2 * workers`` events wait, bounding the clouds held.
    """

    def __init__(self, workers: int, commit):
        from concurrent.futures import ThreadPoolExecutor

        self.commit = commit
        self.workers = workers
        self.pool = ThreadPoolExecutor(max_workers=workers) if workers > 1 else None
        self.queue: deque = deque()

    def submit(self, item, build) -> None:
        if self.pool is None:
            self.commit(item, build())
            return
        self.queue.append((item, self.pool.submit(build)))
        while self.queue and (self.queue[0][1].done() or len(self.queue) > 2 * self.workers):
            item0, future = self.queue.popleft()
            self.commit(item0, future.result())

    def close(self, *, drain: bool) -> None:
        """Commit what is left (``drain``) or drop it (after an error), and stop the threads."""
        try:
            while drain and self.queue:
                item0, future = self.queue.popleft()
                self.commit(item0, future.result())
        finally:
            if self.pool is not None:
                for _, future in self.queue:
                    future.cancel()
                self.pool.shutdown(wait=True)


class LogClock:
    """Poses and angles interpolated at any time, with the pose gap that time falls in."""

    def __init__(self, streams: LogStreams, origin_m: np.ndarray):
        p = streams.poses
        self.t = p.t_s
        # Positions relative to the store's world origin (float64): map coordinates such as UTM
        # (northing 6.7e6 m) would resolve only 0.5 m in the float32 roi_pose.
        self.xyz = p.xyz - origin_m
        roll, pitch, yaw = matrix_to_rpy(p.rot)
        self.rpy = np.stack([np.unwrap(roll), np.unwrap(pitch), np.unwrap(yaw)], axis=1)
        self.j = streams.joints
        self._last: tuple[float, tuple] | None = None

    @staticmethod
    def _span(series: np.ndarray, t: np.ndarray) -> slice:
        # np.interp scans its whole table: interpolate within the few samples around t only.
        a = max(int(np.searchsorted(series, t.min(), side="right")) - 2, 0)
        b = min(int(np.searchsorted(series, t.max(), side="left")) + 2, len(series))
        return slice(a, b)

    def pose(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Positions ``(N, 3)``, rotations ``(N, 3, 3)`` and roll/pitch/yaw ``(N, 3)`` at ``t_s``
        (arrays the caller does not modify)."""
        t = np.atleast_1d(t_s)
        # A cloud's stamp is asked for twice (its transform, the bucket's box), and the LiDARs of one
        # trigger share it: keep the last single-time pose.
        single = t.size == 1
        last = self._last
        if single and last is not None and last[0] == t[0]:
            return last[1]
        w = self._span(self.t, t)
        tt, xyz_w, rpy_w = self.t[w], self.xyz[w], self.rpy[w]
        xyz = np.stack([np.interp(t, tt, xyz_w[:, k]) for k in range(3)], axis=1)
        rpy = np.stack([np.interp(t, tt, rpy_w[:, k]) for k in range(3)], axis=1)
        out = xyz, rotation_matrices(rpy[:, 2], rpy[:, 1], rpy[:, 0]), rpy
        if single:
            self._last = (float(t[0]), out)
        return out

    def pose_xyz_rot(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions and rotations at ``t_s`` (the ``pose_at`` of :func:`points_to_world`)."""
        xyz, rot, _ = self.pose(t_s)
        return xyz, rot

    def angles(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.atleast_1d(t_s)
        w = self._span(self.j.t_s, t)
        jt = self.j.t_s[w]
        return np.interp(t, jt, self.j.boom_rad[w]), np.interp(t, jt, self.j.bucket_rad[w])

    def gap(self, t0: float, t1: float, series: np.ndarray) -> tuple[float, float]:
        """Largest gap between samples of ``series`` covering ``[t0, t1]`` and where it starts."""
        i0 = max(int(np.searchsorted(series, t0, side="right")) - 1, 0)
        i1 = min(int(np.searchsorted(series, t1, side="left")), len(series) - 1)
        if t0 < series[0] or t1 > series[-1]:
            return float("inf"), float(series[0] if t0 < series[0] else series[-1])
        if i1 <= i0:
            return 0.0, t0
        d = np.diff(series[i0 : i1 + 1])
        k = int(np.argmax(d))
        return float(d[k]), float(series[i0 + k])


def _bucket_boxes(kin: LoaderKinematics, clock: LogClock, t_s: float, margin_m: float):
    boom, bucket = clock.angles(np.array([t_s]))
    fk = kin.forward(boom, bucket)
    xyz, rot, _ = clock.pose(np.array([t_s]))
    lo, hi = kin.bucket_box()
    centre = xyz[0] + rot[0] @ (fk["pin"][0] + fk["bucket_rot"][0] @ (0.5 * (lo + hi)))
    return [(centre, rot[0] @ fk["bucket_rot"][0], 0.5 * (hi - lo) + margin_m)]


def _trajectory(ev: LoadingEvent, clock: LogClock, kin: LoaderKinematics, source: str) -> BucketTrajectory:
    """The lip's path from the angle sensors and the RTK pose, frames at the joint-state times."""
    jt = clock.j.t_s
    k0 = int(np.searchsorted(jt, ev.start_s, side="left"))
    k1 = int(np.searchsorted(jt, ev.retreat_s, side="right"))
    t = jt[k0:k1]
    boom, bucket = clock.j.boom_rad[k0:k1], clock.j.bucket_rad[k0:k1]
    fk = kin.forward(boom, bucket)
    xyz, rot, rpy = clock.pose(t)
    lip = np.einsum("nij,nj->ni", rot, fk["lip"]) + xyz
    # The bucket pitches with the machine: linkage pitch plus the vehicle's (roll taken as the vehicle's).
    return BucketTrajectory(
        t, lip, rpy[:, 2], fk["pitch"] + rpy[:, 1], rpy[:, 0], np.zeros(t.size, dtype=np.uint8), source
    )


def _lip_depth(traj: BucketTrajectory, pre) -> np.ndarray:
    """Depth of the lip below the pre-scoop surface at each frame [m] (NaN off the map or unobserved)."""
    i, j = pre.index_of(traj.lip_xyz[:, 0], traj.lip_xyz[:, 1])
    inside = (i >= 0) & (i < pre.shape[0]) & (j >= 0) & (j < pre.shape[1])
    surf = np.full(len(traj), np.nan)
    surf[inside] = pre.z[i[inside], j[inside]]
    return surf - traj.lip_xyz[:, 2]


def _label_phases(
    traj: BucketTrajectory, pre, boom: np.ndarray, bucket: np.ndarray, profile: LogProfile
) -> np.ndarray:
    """Phases: approach until the lip is below the pre-scoop surface, then cut, curl, lift (by rates)."""
    o = profile.segmentation
    t = traj.t_s
    dt = np.gradient(t) if len(t) > 1 else np.ones(1)
    # Curl rate: the bucket's rotation relative to the boom, as in the segmentation.
    rate_bucket = np.gradient(bucket) / dt if len(t) > 1 else np.zeros(1)
    rate_boom = np.gradient(boom) / dt if len(t) > 1 else np.zeros(1)
    phase = np.full(len(traj), PHASE_APPROACH, dtype=np.uint8)
    cutting = np.flatnonzero(_lip_depth(traj, pre) > CUT_DEPTH_M)
    curl = np.flatnonzero(rate_bucket > o.curl_rate_radps)
    c0 = int(cutting[0]) if cutting.size else (int(curl[0]) if curl.size else len(t))
    phase[c0:] = PHASE_CUT
    curl = curl[curl >= c0]
    if curl.size:
        phase[int(curl[0]) :] = PHASE_CURL
        lift = np.flatnonzero((rate_boom > o.lift_rate_radps) & (np.arange(len(t)) > curl[0]))
        if lift.size:
            phase[int(lift[0]) :] = PHASE_LIFT
    return phase


def _check_calibration(
    by_lidar: dict[str, list[np.ndarray]], spec: GridSpec, profile: LogProfile, where: str
) -> None:
    """LiDARs that see the same cells must agree on their height, or the extrinsics do not fit."""
    grids = {
        name: grid_points(np.concatenate(pts), spec, min_points=profile.heightmap.min_points).z
        for name, pts in by_lidar.items()
        if pts and sum(len(p) for p in pts)
    }
    names = sorted(grids)
    tol = profile.heightmap.calibration_tolerance_m
    for a_i, a in enumerate(names):
        for b in names[a_i + 1 :]:
            both = np.isfinite(grids[a]) & np.isfinite(grids[b])
            if both.sum() < 20:
                continue
            d = float(np.median(grids[b][both] - grids[a][both]))
            if abs(d) > tol:
                raise InputError(
                    f"{where}: calibration of {b} does not fit {a}: on {int(both.sum())} cells both see, "
                    f"{b}'s points sit {d:+.2f} m {'above' if d > 0 else 'below'} {a}'s "
                    f"(tolerance {tol:.2f} m); check the extrinsics"
                )


def event_heightmaps(
    pending: _Pending, traj: BucketTrajectory, profile: LogProfile, bucket: Bucket, where: str
):
    """Pre- and post-scoop world grids of one event (post ICP-aligned) and the ICP result."""
    h = profile.heightmap
    spec = pending.spec
    _check_calibration(pending.pre_by_lidar, spec, profile, where)
    pre_pts = np.concatenate(pending.pre)
    post_pts = np.concatenate(pending.post)
    local = traj.transformed(_tip_frame(traj)).lip_xyz
    keep_out = (
        float(local[:, 0].min()) - h.icp_exclude_m,
        float(local[:, 0].max()) + bucket.floor_length_m + h.icp_exclude_m,
        0.5 * bucket.outer_width_m + h.icp_exclude_m,
    )
    icp = align_post_to_pre(
        pre_pts,
        post_pts,
        origin_xy=traj.lip_xyz[0, :2],
        heading_rad=float(traj.heading_rad[0]),
        keep_out=keep_out,
        max_distance_m=h.icp_max_distance_m,
    )
    if icp.used:
        post_pts = apply_transform(post_pts, icp.transform)
    pre = grid_points(pre_pts, spec, min_points=h.min_points)
    post = grid_points(post_pts, spec, min_points=h.min_points)
    return pre, post, icp


def _tip_frame(traj: BucketTrajectory):
    from wam.geometry.roi import RoiFrame

    return RoiFrame(float(traj.lip_xyz[0, 0]), float(traj.lip_xyz[0, 1]), float(traj.heading_rad[0]))


class _Converter:
    def __init__(
        self,
        out: Path,
        profile: LogProfile,
        progress: bool | None,
        *,
        bags: Sequence[Path] = (),
        salvage: bool = False,
        workers: int = 1,
    ):
        self.out = out
        self.salvage = salvage
        self.workers = workers
        self.profile = profile
        self.bucket = profile.make_bucket()
        self.spec = roi_spec(profile.roi)
        self.kin = LoaderKinematics.from_profile(profile.kinematics, source=f"log profile {profile.source}")
        # The joint stops of the loader model (loader.xml), for checking the angle streams.
        self.joint_ranges_rad = (self.kin.joint_range_rad("boom"), self.kin.joint_range_rad("bucket"))
        self.writer: StoreWriter | None = None
        self.next_episode = 0
        self.bags = [p.name for p in bags]
        # World position [m] (float64, x, y, z) that the store's poses and heights are relative to.
        self.world_origin_m: list[float] | None = None
        # Events a killed earlier run committed: (bag name, event index) -> episode id.
        self.done: dict[tuple[str, int], int] = {}
        self.progress = progress
        self.extrinsics: dict = {}

    def _store(self) -> StoreWriter:
        if self.writer is None:
            self.writer = StoreWriter(
                self.out,
                domain="field",
                roi_cells=self.spec.cells,
                resolution_m=self.spec.resolution_m,
                bucket_capacity_m3=self.bucket.heaped_capacity_m3,
                tau_h_m=self.profile.tau_h_m,
                provenance={
                    "generator": "wam convert field-logs",
                    "version": wam.__version__,
                    "config": self.profile.raw,
                    "seed": None,
                    "bags": self.bags,
                    "world_origin_m": self.world_origin_m,
                },
                # An event is one one-sample episode: committing each alone would re-encode the
                # shared last chunk of every array per event. Commit a chunk's worth of events at a
                # time (and at least every COMMIT_INTERVAL_S); a run that fails removes its store,
                # so waiting events are never needed after a crash.
                commit_every=sample_chunk_length(self.spec.cells),
                commit_interval_s=COMMIT_INTERVAL_S,
            )
        return self.writer

    def resume(self) -> None:
        """Reopen the store a killed run of this conversion left (same profile and bags)."""
        found = SampleStore.open(self.out).provenance
        if found.get("generator") != "wam convert field-logs":
            raise StoreError(f"store {self.out}: exists already and was not written by convert field-logs; "
                             f"convert into a new path")
        if found.get("bags") != self.bags:
            raise StoreError(f"store {self.out}: cannot resume: converted from bags {found.get('bags')}, "
                             f"this run converts {self.bags}; convert into a new path")
        self.world_origin_m = found.get("world_origin_m")
        writer = self._store()  # checks the profile (provenance config) and the store's parameters
        table = SampleStore.open(self.out).episodes_table()
        for eid, bag, event in zip(table["id"], table.get("bag", []), table.get("event", []), strict=False):
            self.done[(str(bag), int(event))] = int(eid)
        self.next_episode = max(writer.committed_episodes, default=-1) + 1

    def _window(self, ev: LoadingEvent, clock: LogClock) -> GridSpec:
        """The world-aligned grid of an event: ahead of the lip at the scoop's first frame."""
        boom, bucket = clock.angles(np.array([ev.start_s]))
        xyz, rot, rpy = clock.pose(np.array([ev.start_s]))
        lip = xyz[0] + rot[0] @ self.kin.forward(boom, bucket)["lip"][0]
        yaw = rpy[0, 2]
        centre = lip[:2] + WINDOW_AHEAD_M * np.array([np.cos(yaw), np.sin(yaw)])
        h = self.profile.heightmap
        return window_spec(centre, extent_m=h.extent_m, resolution_m=h.resolution_m)

    def _assign_labels(self, events: list[LoadingEvent], streams: LogStreams) -> list[float | None]:
        o = self.profile.segmentation
        used = np.zeros(streams.labels_t_s.size, dtype=bool)
        out: list[float | None] = []
        order = np.argsort(streams.labels_t_s, kind="stable")
        lt, lv = streams.labels_t_s[order], streams.labels_m3[order]
        for k, ev in enumerate(events):
            t0 = ev.post_dwell[0] - 0.5
            t1 = ev.post_dwell[1] + o.label_window_s
            if k + 1 < len(events):
                t1 = min(t1, events[k + 1].start_s)
            a, b = np.searchsorted(lt, t0, side="left"), np.searchsorted(lt, t1, side="right")
            free = [i for i in range(a, b) if not used[i]]
            if free:
                used[free[0]] = True
                out.append(float(lv[free[0]]))
            else:
                out.append(None)
        return out

    def convert_bag(self, path: Path, report: ConversionReport) -> None:
        p = self.profile
        with BagReader(path, salvage=self.salvage) as bag:
            cuts = _dropped_spans(bag)
            report.salvaged.extend(r.describe() for r in bag.salvaged)
            streams = read_streams(bag, p, joint_ranges_rad=self.joint_ranges_rad)
            self.extrinsics = streams.extrinsics
            if self.world_origin_m is None:
                # Zero where float32 resolves the log's coordinates to 0.5 mm (a site frame); else the
                # first pose on a multiple of WORLD_ORIGIN_STEP_M, so cells stay on multiples of the
                # resolution and the origin is exact in float64.
                first = streams.poses.xyz[0, :2]
                far = np.abs(first).max() >= WORLD_ORIGIN_FAR_M
                step = WORLD_ORIGIN_STEP_M
                self.world_origin_m = [float(np.round(v / step) * step) if far else 0.0 for v in first]
                self.world_origin_m.append(0.0)
            clock = LogClock(streams, np.asarray(self.world_origin_m, dtype=np.float64))
            t = clock.t
            boom, bucket = clock.angles(t)
            speed = signed_speed(t, clock.xyz[:, :2], clock.rpy[:, 2], window_s=p.segmentation.speed_window_s)
            events, skipped = find_events(t, speed, boom, bucket, options=p.segmentation)
            labels = self._assign_labels(events, streams)
            pending: list[_Pending] = []
            for k, (ev, label) in enumerate(zip(events, labels, strict=True)):
                rec = EventRecord(str(path), k, ev.pre_dwell[0], ev.post_dwell[1], "pending")
                item = _Pending(ev, rec, label)
                item.spec = self._window(ev, clock)
                for series, topic in ((clock.t, p.pose_topic), (clock.j.t_s, p.joints_topic)):
                    gap, at = clock.gap(ev.pre_dwell[0], ev.post_dwell[1], series)
                    if gap > p.segmentation.max_pose_gap_s:
                        item.gap = (
                            f"bag {path}: topic {topic}: gap of {gap:.2f} s in the event at t={at:.3f} s "
                            f"(more than {p.segmentation.max_pose_gap_s:.2f} s)"
                        )
                        break
                item.cut = _cut_through(cuts, ev.pre_dwell[0], ev.post_dwell[1] + CLOUD_LATENCY_S)
                label_end = ev.post_dwell[1] + p.segmentation.label_window_s
                if not item.cut and label is None and _cut_through(cuts, ev.post_dwell[1], label_end):
                    item.cut_label = _cut_through(cuts, ev.post_dwell[1], label_end)
                pending.append(item)
            last_end = max((ev.post_dwell[1] for ev in events), default=-np.inf)
            for s in skipped:
                reason = s.reason
                # A stretch after the last event may lack its stages because the log ends in it.
                cut = _cut_through(cuts, s.t0_s, np.inf) if s.t0_s > last_end else ""
                if cut:
                    reason += f" ({cut})"
                report.records.append(EventRecord(str(path), -1, s.t0_s, s.t1_s, "skipped", reason))
            self._scan_clouds(bag, path, clock, pending, report)

    def _scan_clouds(
        self, bag: BagReader, path: Path, clock: LogClock, pending: list[_Pending], report: ConversionReport
    ) -> None:
        p = self.profile
        frames = {lidar.topic: lidar.frame for lidar in p.lidars}
        lidars = {lidar.topic: lidar for lidar in p.lidars}
        windows: list[tuple[float, float, int, str]] = []
        prev_retreat = -np.inf
        for k, item in enumerate(pending):
            ev = item.event
            # Pre-scoop keyframes: the last scans before the dwell ends, none from before the previous
            # event's retreat began (its bucket is out of the pile: the terrain is the same since).
            # Post: from the retreat on. Where the loader stands from one retreat to the next scoop,
            # the two events share one dwell, and a scan in it is post of one and pre of the next.
            pre0 = max(ev.pre_dwell[1] - p.heightmap.pre_window_s, prev_retreat + 1e-3)
            windows.append((pre0, ev.pre_dwell[1], k, "pre"))
            windows.append((ev.retreat_s, ev.post_dwell[1], k, "post"))
            prev_retreat = ev.retreat_s
        windows.sort()
        starts = [w[0] for w in windows]
        longest = max((w[1] - w[0] for w in windows), default=0.0)
        ext = self.extrinsics
        last_stamp: dict[str, int] = {}
        boxes_t, boxes = None, []
        done = 0
        bar = progress_bar(
            total=len(pending),
            desc=f"converting {path.name}",
            unit="event",
            disable=(not self.progress) if self.progress is not None else None,
        )
        flight = _InFlight(self.workers, self._commit)
        streamed = False
        try:
            for topic, t_ns, data in self._window_clouds(bag, frames, windows, pending):
                t = t_ns * 1e-9
                # Windows are on the header-stamp clock, like the poses; the receive time t only says
                # which windows the scan may fall in (its stamp is at most CLOUD_LATENCY_S earlier),
                # so that scans outside every window are never decoded. Windows overlap where two
                # events share a dwell.
                near = []
                w = bisect.bisect_right(starts, t) - 1
                while w >= 0 and windows[w][0] >= t - longest - CLOUD_LATENCY_S:
                    item = pending[windows[w][2]]
                    if windows[w][1] >= t - CLOUD_LATENCY_S and not (item.gap or item.cut):
                        near.append(windows[w])
                    w -= 1
                # Finish every event whose post-scoop dwell the stream has passed.
                while done < len(pending) and pending[done].event.post_dwell[1] + CLOUD_LATENCY_S + 0.5 < t:
                    self._finish(pending[done], clock, report, flight)
                    done += 1
                    bar.update(1)
                if not near:
                    continue
                msg = bag.decode(topic, t_ns, data)
                stamp = stamp_ns(msg.header.stamp)
                hits = [h for h in near if h[0] <= stamp * 1e-9 <= h[1]]
                if not hits:
                    continue
                where = f"bag {path}: topic {topic} at t={stamp * 1e-9:.3f} s: "
                if topic in last_stamp and stamp < last_stamp[topic]:
                    raise InputError(
                        f"{where}time goes backwards (header stamp after {last_stamp[topic] * 1e-9:.3f} s)"
                    )
                last_stamp[topic] = stamp
                if msg.header.frame_id != frames[topic]:
                    raise InputError(
                        f"{where}cloud is in frame {msg.header.frame_id!r}, the profile says "
                        f"{frames[topic]!r}; the calibration does not fit this log"
                    )
                lidar = lidars[topic]
                fields = ("x", "y", "z") + ((lidar.time_field,) if lidar.time_field else ())
                pts = read_points(msg, fields, source=where)
                ts = stamp * 1e-9
                if ts != boxes_t:  # the LiDARs of one trigger share a stamp, and the bucket's box
                    boxes_t = ts
                    boxes = _bucket_boxes(self.kin, clock, ts, p.heightmap.self_filter_margin_m)
                e = ext[frames[topic]]
                # Off the bucket and inside the window of each event the cloud is a keyframe of.
                plan = [
                    (sp.x0_m, sp.x0_m + sp.nx * sp.resolution_m, sp.y0_m, sp.y0_m + sp.ny * sp.resolution_m)
                    for sp in (pending[k].spec for _, _, k, _ in hits)
                ]
                if lidar.time_field:
                    # np.linalg.norm's sum of squares, without its slow reduction over the short axis.
                    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
                    rng = np.sqrt(x * x + y * y + z * z)
                    pts = pts[(rng >= MIN_RANGE_M) & (rng <= p.heightmap.max_range_m)]
                    # A sweep with per-point time is de-skewed: each point with the pose at its own time.
                    world_all = points_to_world(
                        pts[:, :3], ts + pts[:, 3] * lidar.time_scale_s, clock.pose_xyz_rot,
                        extrinsic_rot=e.rot, extrinsic_xyz=e.xyz,
                    )
                    keep = window_masks(world_all, boxes, plan)
                else:
                    r_sw, offset = sensor_pose(
                        ts, clock.pose_xyz_rot, extrinsic_rot=e.rot, extrinsic_xyz=e.xyz
                    )
                    world_all, keep = keyframe_points(
                        pts, r_sw, offset, min_range_m=MIN_RANGE_M, max_range_m=p.heightmap.max_range_m,
                        boxes=boxes, windows=plan,
                    )
                if not len(world_all):
                    for _, _, k, _ in hits:
                        pending[k].empty.append(f"{topic} at t={stamp * 1e-9:.3f} s")
                    continue
                for (_, _, k, which), in_window in zip(hits, keep, strict=True):
                    item = pending[k]
                    world = world_all[in_window]
                    if which == "pre":
                        item.pre.append(world)
                        item.pre_by_lidar.setdefault(frames[topic], []).append(world)
                    else:
                        item.post.append(world)
            while done < len(pending):
                self._finish(pending[done], clock, report, flight)
                done += 1
                bar.update(1)
            streamed = True
        finally:
            try:
                flight.close(drain=streamed)
            finally:
                bar.close()

    @staticmethod
    def _window_clouds(bag: BagReader, frames, windows, pending: list[_Pending]):
        """The undecoded clouds received while a keyframe window is open, in time order.

        Only the bag's chunks that overlap a window are read: in a continuous log (clouds all the
        time, not only at keyframes) most clouds lie between events and are never read from disk.
        A cloud's stamp is at most CLOUD_LATENCY_S before its receive time, so a window
        ``[w0, w1]`` on the stamp clock is read as ``[w0, w1 + CLOUD_LATENCY_S]`` on receive time.
        """
        spans: list[list[float]] = []
        for w0, w1, k, _ in windows:  # sorted by start
            if pending[k].gap or pending[k].cut:
                continue
            if spans and w0 <= spans[-1][1]:
                spans[-1][1] = max(spans[-1][1], w1 + CLOUD_LATENCY_S)
            else:
                spans.append([w0, w1 + CLOUD_LATENCY_S])
        for a, b in spans:
            yield from bag.raw(frames, start_ns=int(np.floor(a * 1e9)), stop_ns=int(np.ceil(b * 1e9)) + 1)

    def _finish(self, item: _Pending, clock: LogClock, report: ConversionReport, flight: _InFlight) -> None:
        """An event the cloud stream has passed: check it, then build and commit its sample."""
        rec = item.record
        report.records.append(rec)
        earlier = self.done.get((Path(rec.bag).name, rec.index))
        if earlier is not None:
            rec.status, rec.episode = "converted", earlier
            rec.reason = "converted by an earlier run (resumed)"
            return
        rec.pre_points = int(sum(len(x) for x in item.pre))
        rec.post_points = int(sum(len(x) for x in item.post))
        if item.cut:
            rec.status, rec.reason = "skipped", f"cut off: {item.cut}"
            return
        if item.gap:
            rec.status, rec.reason = "skipped", f"pose gap: {item.gap}"
            return
        for name, pts in (("pre-scoop", item.pre), ("post-scoop", item.post)):
            if not pts:
                detail = f" (empty or all-NaN clouds: {', '.join(item.empty[:3])})" if item.empty else ""
                rec.status, rec.reason = "skipped", f"no LiDAR points in the {name} keyframes{detail}"
                return
        where = f"bag {rec.bag}: event {rec.index} at t={item.event.start_s:.3f} s"
        # The kinematic model (one MuJoCo data) is used here, in the stream's thread, only.
        traj = _trajectory(item.event, clock, self.kin, where)
        if len(traj) < 2:
            rec.status, rec.reason = "skipped", "fewer than two angle samples in the scoop"
            return
        flight.submit(item, lambda: self._build(item, traj, clock, where))

    def _build(
        self, item: _Pending, traj: BucketTrajectory, clock: LogClock, where: str
    ) -> dict[str, np.ndarray] | None:
        """An event's sample (its episode id set on commit), or None with the reason in its record.

        Touches only the event's own record and data, so events build in parallel threads.
        """
        rec = item.record
        pre, post, icp = event_heightmaps(item, traj, self.profile, self.bucket, where)
        rec.icp = f"fitness {icp.fitness:.2f}, rmse {icp.rmse_m:.3f} m" if icp.used else icp.reason
        rec.icp_used = icp.used
        if np.isfinite(icp.residual_before_m):
            rec.icp_residual_before_m = round(icp.residual_before_m, 5)
            rec.icp_residual_after_m = round(icp.residual_after_m, 5)
        # A loading event penetrates the pile: a drive with the bucket carried above the ground is no
        # scoop however the boom and bucket move.
        depth = _lip_depth(traj, pre)
        if not np.any(depth > CUT_DEPTH_M):
            seen = np.isfinite(depth).any()
            deepest = f"at most {np.nanmax(depth):+.2f} m" if seen else "never over the map"
            rec.status, rec.reason = "skipped", (
                f"no penetration: the lip never goes {CUT_DEPTH_M:.2f} m below the pre-scoop surface "
                f"({deepest})"
            )
            return None
        boom, bucket = clock.angles(traj.t_s)
        traj.phase = _label_phases(traj, pre, boom, bucket, self.profile)
        label, valid = item.label, item.label is not None
        bound = VOLUME_CAPACITY_FACTOR * self.bucket.heaped_capacity_m3
        if valid and not (np.isfinite(label) and 0.0 <= label <= bound):
            rec.reason = (
                f"label {label} m^3 is not a loaded volume (0..{bound:.1f} m^3): kept without a label"
            )
            valid = False
        elif not valid:
            rec.reason = "no volume label: kept with volume_valid = 0"
            if item.cut_label:
                rec.reason += f" ({item.cut_label}, inside its label window)"
        sample = make_sample(
            pre,
            post,
            traj,
            bucket=self.bucket,
            spec=self.spec,
            volume_m3=label if valid else None,
            volume_valid=valid,
            episode=0,
            step=0,
        )
        rec.valid_cells = int(sample["valid"].sum())
        if rec.valid_cells == 0:
            rec.status, rec.reason = "skipped", "no ROI cell is observed both before and after the scoop"
            return None
        rec.volume_m3, rec.volume_valid = (float(label) if valid else None), bool(valid)
        # The clouds are no longer needed (a pool of events in flight holds only their samples).
        item.pre, item.post, item.pre_by_lidar = [], [], {}
        return sample

    def _commit(self, item: _Pending, sample: dict[str, np.ndarray] | None) -> None:
        """Write a built event to the store, in event order (episode ids follow it)."""
        rec = item.record
        if sample is None:
            return
        eid = self.next_episode
        sample["episode"] = np.asarray(eid, dtype=sample["episode"].dtype)[()]
        self._store().append_episode(
            eid,
            stack_samples([sample]),
            context={
                "bag": Path(rec.bag).name,
                "event": rec.index,
                "t_start_s": rec.t_start_s,
                "t_end_s": rec.t_end_s,
            },
        )
        self.next_episode += 1
        rec.status, rec.episode = "converted", eid


def convert_field_logs(
    bags: Sequence[str | Path],
    *,
    out: str | Path,
    profile: LogProfile | str | Path | None = None,
    report_path: str | Path | None = None,
    progress: bool | None = None,
    salvage: bool = False,
    workers: int = 1,
) -> ConversionReport:
    """Convert loader bags into the sample store ``out``; return (and optionally write) the report.

    ``salvage``: read a bag whose MCAP file was cut off (a recorder killed mid-write) up to its last
    complete chunk and convert the events that end before the cut (see the module docstring);
    without it such a bag is refused.

    ``workers``: threads that build events (ICP, gridding, samples) while the bag is streamed; the
    store is the same for any number.

    Raises:
        InputError: A bag or the profile is bad (missing topic, wrong type, corrupt file, time going
            backwards, calibration that does not fit), or no event could be converted. The store is
            then removed if this call created it.
        StoreError: ``out`` exists and is not a store this conversion (same profile and bags) left.
    """
    t0 = time.perf_counter()
    out = Path(out)
    resuming = out.exists()
    if resuming and not (out / "zarr.json").is_file():
        raise StoreError(f"store {out}: exists already and is not a sample store; convert into a new path")
    if not isinstance(profile, LogProfile):
        profile = load_profile(profile)
    paths = [Path(b) for b in bags]
    if not paths:
        raise InputError("convert field-logs: no bag given")
    if report_path is not None:
        _prepare_report(Path(report_path))
    report = ConversionReport(str(out), [str(b) for b in paths], terms=REPORT_TERMS)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"convert field-logs: workers must be an integer >= 1, got {workers!r}")
    conv = _Converter(out, profile, progress, bags=paths, salvage=salvage, workers=workers)
    try:
        if resuming:
            conv.resume()
        for path in paths:
            if not path.exists():
                raise InputError(f"bag {path}: does not exist")
            conv.convert_bag(path, report)
        if conv.writer is None:
            reasons = "; ".join(sorted({e.reason for e in report.skipped})) or "no loading event found"
            raise InputError(
                f"convert field-logs: no event could be converted from "
                f"{', '.join(map(str, paths))} ({reasons})"
            )
        conv.writer.close()
    except BaseException:
        if conv.writer is not None:
            try:
                conv.writer.close()
            except Exception:
                pass
        # A store this run resumed holds another run's events: keep it (it stays valid).
        if not resuming:
            shutil.rmtree(out, ignore_errors=True)
        raise
    report.seconds = time.perf_counter() - t0
    if report_path is not None:
        report.write(report_path)
    return report


def _dropped_spans(bag: BagReader) -> list[tuple[float, float, str]]:
    """Time spans [s] (receive time) a salvaged bag lost: from a cut file's last message to the next
    file's first (or forever), each with the line that names where the bag is cut."""
    spans = []
    for r in bag.salvaged:
        t = (r.end_ns or 0) * 1e-9
        resumes = float("inf") if r.resumes_ns is None else r.resumes_ns * 1e-9
        line = f"the bag is cut at t={t:.3f} s, the last message salvaged from {r.path.name}"
        spans.append((t, resumes, line))
    return spans


def _cut_through(spans: list[tuple[float, float, str]], t0_s: float, t1_s: float) -> str:
    """The line of the first dropped span that ``[t0_s, t1_s]`` reaches into ("" if none)."""
    for a, b, line in spans:
        if t1_s > a and t0_s < b:
            return line
    return ""


def _prepare_report(path: Path) -> None:
    """Make the report's directory before converting, so a bad ``--report`` fails before any work."""
    if path.is_dir():
        raise InputError(f"report {path}: is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"report {path}: cannot create its directory ({err.strerror})") from None
