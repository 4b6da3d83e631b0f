"""``wam convert isaac``: USD particle stages -> sample store, one episode per stage.

Scoops are found in the bucket's motion: its samples are split at still stretches of at least
``min_dwell_s``; a motion is a scoop when its lip passes ``min_cut_depth_m`` below the pre-scoop
surface (others, such as the bucket moving back to the next start, are skipped). Per scoop:

* the pre-scoop map is the bank volume of the particles (each one's solid volume over the packing
  fraction, spread over the plan square of the cube it fills at that packing:
  :func:`wam.geometry.particles.bank_volume_map`, the measure of the loaded volume, so a scoop's map
  drop is its load plus what left the grid) at the last particle sample at or before the motion's
  start, without those already loaded;
* the load is the set of particles inside the bucket (cavity plus 2:1 heap) at the last particle
  sample at or before the motion's end (the end of the lift), with the bucket's pose there; its bulk
  volume is the particles' solid volume over the packing fraction; they count as removed from then on;
* the post-scoop map is the same raster at the last particle sample before the next motion starts
  (or the stage's last);
* the trajectory is the bucket's samples of the motion; phases: approach until the lip first goes
  below the surface, cut while it stays there, curl while the bucket pitches after, then lift.

Every stage is read and converted before the store is written; an error leaves no store.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from wam.adapters.core import make_sample
from wam.errors import InputError, StoreError
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket, BucketPose
from wam.geometry.grid import GridSpec
from wam.geometry.particles import bank_volume_map, loaded_mask, loaded_volume_m3
from wam.geometry.roi import roi_spec
from wam.geometry.trajectory import BucketTrajectory

from .profile import IsaacProfile, load_profile
from .stage import StageData, read_stage

__all__ = ["convert_isaac", "motions", "stage_samples"]

_SPLITS = ("train", "train", "train", "val", "test")


def motions(t_s: np.ndarray, lip: np.ndarray, rot: np.ndarray, *, still_m: float, still_rad: float,
            min_dwell_s: float) -> list[tuple[int, int]]:
    """``(first, last)`` sample indices of each motion between still stretches of ``min_dwell_s``."""
    if len(t_s) < 2:
        return []
    dpos = np.linalg.norm(np.diff(lip, axis=0), axis=1)
    rel = np.einsum("kij,kil->kjl", rot[:-1], rot[1:])
    dang = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    moving = (dpos > still_m) | (dang > still_rad)
    dwell = ~moving & (np.diff(t_s) >= min_dwell_s)
    out, start = [], None
    for k in range(len(moving)):
        if dwell[k]:
            if start is not None:
                out.append((start, k))
                start = None
        elif start is None:
            start = k
    if start is not None:
        out.append((start, len(t_s) - 1))
    return out


def _hpr(rot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Heading (unwrapped along the frames), pitch, roll of ``Rz(h) Ry(p) Rx(r)`` rotations
    (:func:`wam.geometry.bucket.rotation_matrices`)."""
    return (np.unwrap(np.arctan2(rot[:, 1, 0], rot[:, 0, 0])), -np.arcsin(np.clip(rot[:, 2, 0], -1.0, 1.0)),
            np.arctan2(rot[:, 2, 1], rot[:, 2, 2]))


def _grid(data: StageData, profile: IsaacProfile) -> GridSpec:
    g = profile.grid
    if all(g[k] is None for k in ("x0_m", "y0_m", "nx", "ny")) and data.grid is not None:
        return data.grid
    res = float(g["resolution_m"])
    p = data.particles[0]
    x0 = g["x0_m"] if g["x0_m"] is not None else math.floor(p[:, 0].min() / res) * res
    y0 = g["y0_m"] if g["y0_m"] is not None else math.floor(p[:, 1].min() / res) * res
    nx = g["nx"] if g["nx"] is not None else math.ceil((p[:, 0].max() - x0) / res)
    ny = g["ny"] if g["ny"] is not None else math.ceil((p[:, 1].max() - y0) / res)
    return GridSpec(int(nx), int(ny), float(x0), float(y0), res)


def _at_or_before(times: np.ndarray, t: float) -> int:
    k = int(np.searchsorted(times, t + 1e-9, side="right")) - 1
    return max(k, 0)


def stage_samples(data: StageData, profile: IsaacProfile, *, episode: int,
                  bucket: Bucket = DEFAULT_BUCKET) -> tuple[list[dict], list[str]]:
    """The samples of one stage's scoops, and one line per motion skipped."""
    seg = profile.segmentation
    spec = _grid(data, profile)
    phi = profile.packing_fraction or data.packing_fraction or 0.6
    runs = motions(data.bucket_t_s, data.bucket_lip, data.bucket_rot, still_m=seg["still_tolerance_m"],
                   still_rad=seg["still_tolerance_rad"], min_dwell_s=seg["min_dwell_s"])
    n = data.particles.shape[1]
    removed = np.zeros(n, bool)
    samples, skipped = [], []
    r = data.radii_m
    for m, (a, b) in enumerate(runs):
        t_a, t_b = data.bucket_t_s[a], data.bucket_t_s[b]
        k_pre = _at_or_before(data.particle_t_s, t_a)
        pre = bank_volume_map(data.particles[k_pre][~removed], r[~removed], spec, packing_fraction=phi)
        lip, rot = data.bucket_lip[a:b + 1], data.bucket_rot[a:b + 1]
        heading, pitch, roll = _hpr(rot)
        i, j = pre.index_of(lip[:, 0], lip[:, 1])
        ok = (i >= 0) & (i < spec.nx) & (j >= 0) & (j < spec.ny)
        ground = np.where(ok, pre.z[np.clip(i, 0, spec.nx - 1), np.clip(j, 0, spec.ny - 1)], 0.0)
        below = np.flatnonzero(lip[:, 2] < ground - seg["min_cut_depth_m"])
        if below.size == 0:
            skipped.append(f"{data.source}: motion {m} ({t_a:.2f}-{t_b:.2f} s): the lip never cuts "
                           f"the surface")
            continue
        k_lift = _at_or_before(data.particle_t_s, t_b)
        if data.particle_t_s[k_lift] < t_a - 1e-9:
            skipped.append(f"{data.source}: motion {m}: no particle sample during the scoop")
            continue
        end = BucketPose(lip[-1], heading[-1], pitch[-1], roll[-1])
        pts = data.particles[k_lift]
        inside = loaded_mask(pts, bucket, end) & ~removed
        remaining = 1.0 - removed.mean()
        vol = loaded_volume_m3(pts[inside], 4.0 / 3.0 * math.pi * r[inside] ** 3, bucket, end,
                               packing_fraction=phi) if inside.any() else 0.0
        removed |= inside
        t_next = data.bucket_t_s[runs[m + 1][0]] if m + 1 < len(runs) else data.particle_t_s[-1]
        k_post = _at_or_before(data.particle_t_s, t_next)
        post = bank_volume_map(data.particles[k_post][~removed], r[~removed], spec, packing_fraction=phi)
        phase = np.zeros(b - a + 1, np.uint8)
        f0, f1 = int(below[0]), int(below[-1])
        phase[f0:f1 + 1] = 1
        after = np.arange(len(phase)) > f1
        turning = np.concatenate([[False], np.abs(np.diff(pitch)) > seg["still_tolerance_rad"]])
        curl_end = f1 + 1
        while curl_end < len(phase) and turning[curl_end]:
            curl_end += 1
        phase[after] = 3
        phase[f1 + 1:curl_end] = 2
        tr = BucketTrajectory(data.bucket_t_s[a:b + 1] - t_a, lip, heading, pitch, roll, phase,
                              source=f"{data.source} motion {m}")
        samples.append(make_sample(pre, post, tr, bucket=bucket, spec=profile.roi, volume_m3=vol,
                                   action=None, episode=episode, step=len(samples),
                                   remaining_ratio=remaining))
    return samples, skipped


def _stages(source: str | Path) -> list[Path]:
    src = Path(source)
    if src.is_dir():
        paths = sorted(p for p in src.iterdir() if p.suffix in (".usd", ".usda", ".usdc") and
                       not p.name.startswith("."))
        if not paths:
            raise InputError(f"{src}: no .usd/.usda/.usdc stage in this folder")
        return paths
    if not src.exists():
        raise InputError(f"{src}: does not exist")
    return [src]


def convert_isaac(sources: Sequence[str | Path] | str | Path, *, out: str | Path,
                  profile: str | Path | IsaacProfile | None = None, bucket: Bucket = DEFAULT_BUCKET,
                  log=None) -> dict:
    """Convert stages (files or folders of them) into a new store at ``out``; returns a summary."""
    from wam.schemas.store import StoreWriter

    out = Path(out)
    if out.exists():
        raise StoreError(f"store {out}: exists already; convert into a new path")
    prof = profile if isinstance(profile, IsaacProfile) else load_profile(profile)
    if isinstance(sources, (str, Path)):
        sources = [sources]
    paths = [p for s in sources for p in _stages(s)]
    episodes, skipped = [], []
    for k, path in enumerate(paths):
        data = read_stage(path, prof)
        ep = int(data.meta.get("wam:episode", k))
        rows, skip = stage_samples(data, prof, episode=ep, bucket=bucket)
        skipped += skip
        if rows:
            split = str(data.meta.get("wam:split", _SPLITS[ep % 5]))
            episodes.append((ep, rows, split, str(path)))
    if not episodes:
        raise InputError(f"convert isaac: no scoop found in {', '.join(map(str, paths))}"
                         + (f" ({skipped[0]})" if skipped else ""))
    writer = StoreWriter(out, domain=prof.domain, roi_cells=roi_spec(prof.roi).cells,
                         bucket_capacity_m3=bucket.heaped_capacity_m3, tau_h_m=float(prof.tau_h_m),
                         provenance={"generator": "wam.adapters.isaac", "profile": prof.source,
                                     "sources": [str(p) for p in paths]})
    try:
        with writer:
            for ep, rows, split, src in sorted(episodes):
                stacked = {name: np.stack([r[name] for r in rows]) for name in rows[0]}
                writer.append_episode(ep, stacked, context={"stage": src}, split=split)
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)
        raise
    for line in skipped:
        (log or (lambda s: None))(line)
    return {"samples": sum(len(e[1]) for e in episodes), "episodes": len(episodes), "stages": len(paths),
            "skipped": skipped}
