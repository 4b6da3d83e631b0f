"""Chrono output folders to a sample store: one run (folder) is one episode, one scoop one sample.

Per run: find and check its frames (:mod:`.run`), cut the tool motion into scoops (:mod:`.events`),
and for each scoop map the spheres of the settled pre- and post-scoop frames (spheres inside the
bucket left out; by default their bank volume, :func:`wam.geometry.particles.bank_volume_map`, else
their top surface), label the trajectory's phases, count the
load (bulk volume of the spheres inside the bucket at the end of the lift,
:func:`wam.geometry.particles.loaded_volume_m3`), and hand it all to :func:`wam.adapters.core.make_sample`.
A scoop that cannot be labelled is skipped with its reason in the report. An optional
``episode.json`` in a run folder (written by ``wam generate chrono-style``) gives the episode's split,
context and actions; without it the split is the writer's hash split and actions are NaN.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np

import wam
from wam.adapters.core import make_samples_batch
from wam.adapters.report import ConversionReport, ReportTerms
from wam.errors import InputError, StoreError
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket, BucketPose
from wam.geometry.grid import GridSpec, HeightGrid
from wam.geometry.particles import bank_volume_map, loaded_mask, loaded_volume_m3
from wam.geometry.raster import rasterize_top_surface
from wam.geometry.roi import roi_spec
from wam.geometry.trajectory import BucketTrajectory
from wam.schemas.invariants import VOLUME_CAPACITY_FACTOR
from wam.schemas.store import StoreWriter

from .events import find_tool_events, label_phases
from .profile import ChronoProfile, load_profile
from .run import ChronoRun, open_run

__all__ = ["ChronoReport", "ScoopRecord", "convert_chrono", "convert_run", "run_folders", "store_writer"]

EPISODE_FILE = "episode.json"


@dataclass
class ScoopRecord:
    """One scoop of the report."""

    run: str
    index: int
    first_frame: int
    last_frame: int
    status: str  # "converted" or "skipped"
    reason: str = ""
    episode: int | None = None
    volume_m3: float | None = None
    valid_cells: int = 0

    def where(self) -> str:
        return f"{Path(self.run).name} scoop {self.index} [frames {self.first_frame}..{self.last_frame}]"


# A Chrono conversion's report: ``ChronoReport(store, runs)``, one record per scoop of each run.
ChronoReport = partial(ConversionReport, terms=ReportTerms(source="run", record="scoop", sources_key="runs",
                                                           records_key="scoops"))


def run_folders(root: str | Path) -> list[Path]:
    """The runs under ``root``: ``root`` itself when it holds frames, else its sub-folders in name order."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: not a folder")
    subs = sorted(p for p in root.iterdir() if p.is_dir() and not p.name.startswith("."))
    own = [p for p in root.iterdir() if p.is_file() and p.suffix.lower() in (".csv", ".h5", ".hdf5", ".vtk")]
    if own or not subs:
        return [root]
    return subs


def store_writer(out: Path, profile: ChronoProfile, *, bucket: Bucket = DEFAULT_BUCKET,
                 provenance: dict | None = None) -> StoreWriter:
    """The store writer of a Chrono conversion (resumes a store written with the same profile)."""
    spec = roi_spec(profile.roi)
    prov = {"generator": "wam convert chrono", "version": wam.__version__, "config": profile.raw,
            "seed": None}
    prov.update(provenance or {})
    return StoreWriter(out, domain="chrono", roi_cells=spec.cells, resolution_m=spec.resolution_m,
                       bucket_capacity_m3=bucket.heaped_capacity_m3, tau_h_m=profile.tau_h_m, provenance=prov)


def _window(run: ChronoRun, profile: ChronoProfile, pts: np.ndarray, lip_xy: np.ndarray) -> GridSpec:
    """The height maps' world window: the profile's bounds, else the first frame's particles ``pts`` and
    the ground the lip drove over during the scoops (``heightmap.tool_margin_m`` around its path)."""
    if profile.bounds_m is not None:
        x0, y0, x1, y1 = profile.bounds_m
    else:
        if not len(pts):
            raise InputError(f"{run.files[0]}: the first frame holds no particle (set heightmap.bounds_m)")
        m = profile.tool_margin_m
        xy = np.concatenate([pts[:, :2], lip_xy - m, lip_xy + m]) if len(lip_xy) else pts[:, :2]
        (x0, y0), (x1, y1) = xy.min(axis=0), xy.max(axis=0)
    return GridSpec.covering(x0, x1, y0, y1, resolution_m=profile.resolution_m)


def _surface(pts: np.ndarray, radii: np.ndarray, pose: BucketPose, spec: GridSpec, bucket: Bucket,
             profile: ChronoProfile) -> HeightGrid:
    """The map of the spheres outside the bucket, inside the window: their bank volume at the profile's
    packing fraction (the measure of the load) or their top surface (``heightmap.surface``)."""
    keep = ~loaded_mask(pts, bucket, pose) if len(pts) else np.zeros(0, bool)
    x1, y1 = spec.x0_m + spec.nx * spec.resolution_m, spec.y0_m + spec.ny * spec.resolution_m
    keep &= (pts[:, 0] >= spec.x0_m) & (pts[:, 0] < x1) & (pts[:, 1] >= spec.y0_m) & (pts[:, 1] < y1)
    if profile.surface == "bank_volume":
        return bank_volume_map(pts[keep], radii[keep], spec, packing_fraction=profile.packing_fraction,
                               empty_is_ground=profile.empty_is_ground)
    return rasterize_top_surface(pts[keep], radii[keep], spec, empty_is_ground=profile.empty_is_ground)


def _surface_at(grid: HeightGrid):
    z = np.nan_to_num(np.asarray(grid.z, float))
    nx, ny = z.shape

    def at(xy: np.ndarray) -> np.ndarray:
        i, j = grid.index_of(xy[:, 0], xy[:, 1])
        inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        return np.where(inside, z[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)], 0.0)

    return at


def _sidecar(folder: Path) -> dict:
    path = folder / EPISODE_FILE
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: not readable JSON ({err})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a JSON object")
    return data


def convert_run(folder: str | Path, *, profile: ChronoProfile, episode: int, report: ConversionReport,
                bucket: Bucket = DEFAULT_BUCKET) -> tuple[dict[str, np.ndarray] | None, dict]:
    """The samples of one run (stacked, or None when no scoop converts) and its sidecar (split, context)."""
    folder = Path(folder)
    run = open_run(folder, profile, bucket=bucket)
    side = _sidecar(folder)
    pose = run.bucket_pose
    t = run.t_s
    events, odd = find_tool_events(t, pose.lip_xyz, pose.pitch_rad, profile)
    moving = np.concatenate([np.arange(ev.start, ev.end + 1) for ev in events] or [np.zeros(0, int)])
    first_pts, first_r = run.particles(0)
    spec = _window(run, profile, first_pts, pose.lip_xyz[moving, :2])
    # The remaining ratio: the spheres' solid volume before a scoop over that of the run's first frame
    # (only a load taken out of the run lowers it).
    first_solid = float((4.0 / 3.0 * np.pi * first_r**3).sum())
    for a, b, reason in odd:
        report.records.append(ScoopRecord(str(folder), -1, int(run.numbers[a]), int(run.numbers[b]),
                                         "skipped", reason))
    actions = side.get("actions")
    if actions is not None and len(actions) != len(events):
        raise InputError(f"{folder / EPISODE_FILE}: {len(actions)} actions for {len(events)} scoops "
                         f"in the frames")
    cap = VOLUME_CAPACITY_FACTOR * bucket.heaped_capacity_m3
    rows: dict[str, list] = {"pres": [], "posts": [], "trajectories": [], "volumes_m3": [], "actions": [],
                             "steps": [], "remaining_ratios": []}
    records = []
    for k, ev in enumerate(events):
        rec = ScoopRecord(str(folder), k, int(run.numbers[ev.start]), int(run.numbers[ev.end]), "skipped")
        report.records.append(rec)
        pre_pts, pre_r = run.particles(ev.pre)
        pre = _surface(pre_pts, pre_r, pose[ev.pre], spec, bucket, profile)
        sl = slice(ev.start, ev.end + 1)
        phase, reason = label_phases(pose.lip_xyz[sl], pose.pitch_rad[sl], t[sl], _surface_at(pre), profile)
        if phase is None:
            rec.reason = reason
            continue
        end_pts, end_r = run.particles(ev.end)
        solid = 4.0 / 3.0 * np.pi * end_r**3
        volume = loaded_volume_m3(end_pts, solid, bucket, pose[ev.end],
                                  packing_fraction=profile.packing_fraction) if len(end_pts) else 0.0
        if volume > cap:
            rec.reason = (f"loaded volume {volume:.2f} m^3 above {VOLUME_CAPACITY_FACTOR} x the bucket's "
                          f"capacity")
            continue
        post_pts, post_r = run.particles(ev.post)
        post = _surface(post_pts, post_r, pose[ev.post], spec, bucket, profile)
        pre_solid = float((4.0 / 3.0 * np.pi * pre_r**3).sum())
        traj = BucketTrajectory(t[sl], pose.lip_xyz[sl], pose.heading_rad[sl], pose.pitch_rad[sl],
                                pose.roll_rad[sl], phase, source=f"{folder} scoop {k}")
        rows["pres"].append(pre)
        rows["posts"].append(post)
        rows["trajectories"].append(traj)
        rows["volumes_m3"].append(volume)
        rows["actions"].append(None if actions is None else np.asarray(actions[k], float))
        rows["steps"].append(k)
        rows["remaining_ratios"].append(pre_solid / first_solid if first_solid > 0 else float("nan"))
        records.append(rec)
        rec.volume_m3 = float(volume)
    if not records:
        return None, side
    samples = make_samples_batch(rows["pres"], rows["posts"], rows["trajectories"], bucket=bucket,
                                 spec=profile.roi, volumes_m3=rows["volumes_m3"], actions=rows["actions"],
                                 episodes=episode, steps=rows["steps"],
                                 remaining_ratios=rows["remaining_ratios"])
    for rec, valid in zip(records, samples["valid"], strict=True):
        rec.status, rec.episode, rec.valid_cells = "converted", episode, int(valid.sum())
    return samples, side


def convert_chrono(root: str | Path, *, out: str | Path, profile: ChronoProfile | str | Path | None = None,
                   report_path: str | Path | None = None,
                   bucket: Bucket = DEFAULT_BUCKET) -> ConversionReport:
    """Convert the Chrono run(s) under ``root`` into the new store ``out``; return (and write) the report.

    Raises:
        InputError: A bad file or profile, or no scoop converted; the store is then removed.
        StoreError: ``out`` exists already.
    """
    t0 = time.perf_counter()
    out = Path(out)
    if out.exists():
        raise StoreError(f"store {out}: exists already; convert into a new path")
    if not isinstance(profile, ChronoProfile):
        profile = load_profile(profile)
    runs = run_folders(root)
    report = ChronoReport(str(out), [str(r) for r in runs])
    writer = None
    try:
        for eid, folder in enumerate(runs):
            samples, side = convert_run(folder, profile=profile, episode=eid, report=report, bucket=bucket)
            if samples is None:
                continue
            if writer is None:
                writer = store_writer(out, profile, bucket=bucket)
            writer.append_episode(eid, samples, context=side.get("context"), split=side.get("split"))
        if writer is None:
            reasons = "; ".join(sorted({s.reason for s in report.skipped})) or "no scoop found"
            raise InputError(f"convert chrono: no scoop could be converted from {root} ({reasons})")
        writer.close()
    except BaseException:
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass
        shutil.rmtree(out, ignore_errors=True)
        raise
    report.seconds = time.perf_counter() - t0
    if report_path is not None:
        report.write(report_path)
    return report
