"""``wam generate mpm``: episodes of Newton-MPM scoops on MinSlope pile sections, into a sample store.

Episodes run in batches of ``envs`` piles simulated together in one Newton model (GPU throughput).
After every scoop the batch's particle state, the per-episode anchors, random-generator states and
finished samples are checkpointed next to the store (``<out>.ckpt/``), and an episode is appended to
the store (atomically) once its ``scoops`` scoops are done: a killed run resumes at the last scoop.
Splits are pile-geometry disjoint (train/val/test piles of :func:`wam.datagen.minslope.piles.geometries`,
3:1:1 by episode index), hence episode-disjoint.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from wam.adapters.mpm import MPM_TAU_H_M, outcome_sample
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.minslope.piles import geometries
from wam.errors import StoreError
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.roi import roi_spec
from wam.geometry.trajectory import PHASE_APPROACH, BucketTrajectory
from wam.schemas.atomic_store import atomic_write, atomic_write_text
from wam.schemas.store import StoreWriter

from .episode import EpisodeSpec, choose_action, pile_section
from .materials import REPOSE_CALIBRATION_BY_COHESION, mpm_material
from .paths import MPM_PATH_STYLE
from .scene import WALL_BELOW_GROUND_M, MpmScene
from .scoop import below_ground_mask, run_scoops, surface
from .settings import COARSE, SolverSettings
from .warp_env import versions

__all__ = ["APPROACH_LEAD_S", "episode_specs", "generate_mpm", "trim_approach"]

# Simulated time kept before the bucket reaches the face: earlier approach frames are in free air.
APPROACH_LEAD_S = 0.6
_SPLIT_OF_INDEX = ("train", "train", "train", "val", "test")


def episode_specs(n: int, *, seed: int) -> list[EpisodeSpec]:
    """``n`` episodes: pile geometries of their split, materials in rotation, seeds from ``seed``."""
    mats = list(MATERIALS.values())
    out = []
    counters = {"train": 0, "val": 0, "test": 0}
    for i in range(n):
        split = _SPLIT_OF_INDEX[i % 5]
        geoms = geometries(split)
        k = counters[split]
        counters[split] += 1
        mat = mats[(i + i // 5) % len(mats)]
        out.append(EpisodeSpec(i, geoms[k % len(geoms)], mat, seed * 100_003 + i, split))
    return out


def trim_approach(trajectory: BucketTrajectory, *, lead_s: float = APPROACH_LEAD_S) -> BucketTrajectory:
    """The trajectory from ``lead_s`` before the cut starts (the bucket is in the air before)."""
    approach = np.flatnonzero(trajectory.phase == PHASE_APPROACH)
    if len(approach) == 0:
        return trajectory
    t_cut = trajectory.t_s[approach[-1]]
    t0 = max(trajectory.t_s[0], t_cut - lead_s)
    keep = trajectory.t_s >= t0
    return BucketTrajectory(trajectory.t_s[keep], trajectory.lip_xyz[keep], trajectory.heading_rad[keep],
                            trajectory.pitch_rad[keep], trajectory.roll_rad[keep], trajectory.phase[keep],
                            source=trajectory.source)


def _provenance(settings: SolverSettings, *, seed: int, scoops: int, envs: int, device: str,
                section_m: float) -> dict[str, Any]:
    return {
        "generator": "wam.datagen.mpm",
        "config": {"settings": settings.to_dict(), "scoops_per_episode": scoops, "section_m": section_m,
                   "approach_lead_s": APPROACH_LEAD_S, "wall_below_ground_m": WALL_BELOW_GROUND_M,
                   "repose_calibration": {str(c): [list(r) for r in t]
                                          for c, t in REPOSE_CALIBRATION_BY_COHESION.items()},
                   "path_style": asdict(MPM_PATH_STYLE),
                   "materials": {k: mpm_material(m).to_dict() for k, m in MATERIALS.items()}},
        "seed": int(seed),
        "simulator": {"name": "newton.solvers.SolverImplicitMPM", **versions(), "device": device,
                      "envs": envs},
    }


def _save_batch(path: Path, scene: MpmScene, meta: dict, samples: list[list[dict]]) -> None:
    path.mkdir(parents=True, exist_ok=True)
    scene.save_checkpoint(path / "scene.npz")
    flat = {f"{e}/{k}/{name}": v for e, rows in enumerate(samples) for k, row in enumerate(rows)
            for name, v in row.items()}
    atomic_write(path / "samples.npz", lambda f: np.savez(f, **flat))
    atomic_write_text(path / "meta.json", json.dumps(meta))


def _load_batch(path: Path, n_envs: int) -> tuple[dict, list[list[dict]]] | None:
    if not (path / "meta.json").exists():
        return None
    try:
        meta = json.loads((path / "meta.json").read_text())
        samples: list[list[dict]] = [[] for _ in range(n_envs)]
        with np.load(path / "samples.npz") as f:
            rows: dict[tuple[int, int], dict] = {}
            for key in f.files:
                e, k, name = key.split("/")
                rows.setdefault((int(e), int(k)), {})[name] = f[key]
        for (e, k) in sorted(rows):
            samples[e].append(rows[(e, k)])
    except (OSError, ValueError, KeyError) as err:
        raise StoreError(f"{path}: unreadable MPM checkpoint ({err}); delete it to restart") from err
    return meta, samples


def generate_mpm(
    out: str | Path,
    *,
    episodes: int,
    scoops: int,
    device: str = "cpu",
    settings: SolverSettings = COARSE,
    envs: int = 1,
    seed: int = 0,
    section_m: float = 12.0,
    roi: str = "roi10",
    bucket: Bucket = DEFAULT_BUCKET,
    log: Callable[[str], None] | None = None,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Simulate ``episodes`` x ``scoops`` MPM scoops and write them to the store at ``out``.

    Returns a summary: samples written, simulated and wall seconds, particles per pile.
    """
    from tqdm import tqdm

    out = Path(out)
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    show = sys.stderr.isatty() if progress is None else progress
    ckpt_root = out.with_name(out.name + ".ckpt")
    writer = StoreWriter(out, domain="mpm", roi_cells=roi_spec(roi).cells,
                         bucket_capacity_m3=bucket.heaped_capacity_m3, tau_h_m=MPM_TAU_H_M,
                         provenance=_provenance(settings, seed=seed, scoops=scoops, envs=envs, device=device,
                                                section_m=section_m))
    specs = episode_specs(episodes, seed=seed)
    done = writer.committed_episodes
    todo = [s for s in specs if s.episode_id not in done]
    t_wall = time.time()
    written = 0
    particles: list[int] = []
    with writer:
        for b0 in range(0, len(todo), envs):
            batch = todo[b0:b0 + envs]
            ids = [s.episode_id for s in batch]
            sections = [pile_section(s, section_m=section_m, bucket=bucket) for s in batch]
            mats = [mpm_material(s.material) for s in batch]
            scene = MpmScene([g for g, _ in sections], material=mats, settings=settings, bucket=bucket,
                             device=device, seed=seed + ids[0], walls=True)
            particles += [scene.envs[e].count for e in range(len(batch))]
            path = ckpt_root / ("batch_" + "_".join(map(str, ids)))
            state = _load_batch(path, len(batch))
            if state is not None and state[0].get("ids") == ids:
                meta, samples = state
                scene.load_checkpoint(path / "scene.npz")
                anchors = [np.array(a) for a in meta["anchors"]]
                rngs = [np.random.default_rng() for _ in batch]
                for r, st in zip(rngs, meta["rng"], strict=True):
                    r.bit_generator.state = st
                k0 = int(meta["scoop"])
                ended = set(meta.get("ended", []))
                log(f"mpm: resuming episodes {ids} at scoop {k0}")
            else:
                samples = [[] for _ in batch]
                anchors = [a for _, a in sections]
                rngs = [np.random.default_rng([seed, s.episode_id]) for s in batch]
                scene.settle()
                k0 = 0
                ended = set()
                meta = {"ids": ids}
            grids = [g for g, _ in sections]
            for k in range(k0, scoops):
                if len(ended) == len(batch):
                    break
                # A pile cannot leave a finalized Newton model: an ended episode's pile only settles.
                plans = [None if e in ended else
                         choose_action(surface(scene, e, grids[e]), anchors[e], rngs[e], bucket=bucket)
                         for e in range(len(batch))]
                trimmed = [None if p is None else trim_approach(p[1].trajectory) for p in plans]
                steps = max(math.ceil((tr.t_s[-1] - tr.t_s[0]) / settings.dt_s)
                            for tr in trimmed if tr is not None)
                # The remaining ratio is MinSlope's "initial minus loaded" over the initial: only a
                # load removes particles, so it is the active share of the pile's particles. (A ratio
                # of top-surface volumes is not: the bucket loosens the surface, which then stands
                # higher, and one CPU episode read 1.01 after its first scoop.)
                remaining = scene.remaining_fractions()
                with tqdm(total=steps, disable=not show, desc=f"episodes {ids} scoop {k + 1}/{scoops}",
                          leave=False) as bar:
                    outcomes = run_scoops(scene, trimmed, grids, progress=bar.update)
                for e, (plan, oc) in enumerate(zip(plans, outcomes, strict=True)):
                    if plan is None:
                        continue
                    action, scoop = plan
                    if oc.leaked_particles:
                        # Particles fell through the ground plane: the post-scoop map is wrong, and so
                        # would every later scoop of this pile be. The episode ends with its last good
                        # scoop; the leaked particles leave the model.
                        scene.remove(e, np.flatnonzero(below_ground_mask(scene, e)))
                        ended.add(e)
                        log(f"mpm: episode {ids[e]} scoop {k + 1}/{scoops}: {oc.leaked_particles} particles "
                            f"fell through the ground; the episode ends with {len(samples[e])} scoops")
                        continue
                    oc.trajectory = scoop.trajectory  # the full path (ROI frame, sweep) goes in the sample
                    samples[e].append(outcome_sample(oc, bucket=bucket, action=action, episode=ids[e], step=k,
                                                     remaining_ratio=remaining[e], spec=roi))
                    if scoop.face_found:
                        anchors[e] = scoop.b_xy.copy()
                    log(f"mpm: episode {ids[e]} scoop {k + 1}/{scoops}: loaded {oc.loaded_volume_m3:.2f} m^3 "
                        f"({oc.removed_particles} particles), sim {oc.sim_time_s:.1f} s, "
                        f"wall {time.time() - t_wall:.0f} s")
                meta.update(scoop=k + 1, anchors=[a.tolist() for a in anchors],
                            rng=[r.bit_generator.state for r in rngs], ended=sorted(ended))
                _save_batch(path, scene, meta, samples)
            for s, rows in zip(batch, samples, strict=True):
                if not rows:
                    log(f"mpm: episode {s.episode_id} has no good scoop and is not written")
                    continue
                stacked = {name: np.stack([r[name] for r in rows]) for name in rows[0]}
                writer.append_episode(s.episode_id, stacked, context=s.context(), split=s.split)
                written += len(rows)
            shutil.rmtree(path, ignore_errors=True)
    if ckpt_root.exists() and not any(ckpt_root.iterdir()):
        ckpt_root.rmdir()
    return {"samples": written, "episodes": len(todo), "wall_s": time.time() - t_wall,
            "particles_per_pile": particles}
