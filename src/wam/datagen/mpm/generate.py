"""``wam generate mpm``: episodes of Newton-MPM scoops on MinSlope pile sections, into a sample store.

Episodes run in batches of ``envs`` piles simulated together in one Newton model (GPU throughput).
After every scoop the batch's particle state, the per-episode anchors, random-generator states and
finished samples are checkpointed next to the store (``<out>.ckpt/``), and an episode is appended to
the store (atomically) once its ``scoops`` scoops are done: a killed run resumes at the last scoop.
Splits are pile-geometry disjoint (train/val/test piles of :func:`wam.datagen.minslope.piles.geometries`,
3:1:1 by episode index), hence episode-disjoint. The provenance records :data:`GENERATOR_VERSION`; a
store written by another version is never resumed.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wam.adapters.mpm import MPM_TAU_H_M, outcome_sample
from wam.datagen.episodes import EpisodeSpec
from wam.datagen.executors import device_resources, open_executor
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.particle_paths import LEVEL_CROWD_STYLE
from wam.datagen.particle_piles import (
    APPROACH_LEAD_S,
    choose_action,
    episode_specs,
    pile_section,
    trim_approach,
)
from wam.datagen.versions import refuse_other_version
from wam.datagen.warp_env import versions
from wam.errors import StoreError
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import roi_spec
from wam.schemas.atomic_store import atomic_write, atomic_write_text
from wam.schemas.store import EpisodeReorderBuffer, StoreWriter

from .materials import mpm_material, repose_calibration
from .scene import WALL_BELOW_GROUND_M, MpmScene
from .scoop import below_ground_mask, run_scoops, surface
from .settings import COARSE, SolverSettings

__all__ = ["GENERATOR_VERSION", "generate_mpm"]

# Version of the MPM samples' physics and labels (2: bank-volume maps, whose drop closes on the loaded
# volume, instead of top-surface maps; stores written before have none and count as 1; 3: the
# presets take the friction calibrated at the store's particle spacing, 0.1 m on the GPU).
GENERATOR_VERSION = 3


def _provenance(settings: SolverSettings, *, seed: int, scoops: int, envs: int, device: str,
                section_m: float) -> dict[str, Any]:
    return {
        "generator": "wam.datagen.mpm",
        "generator_version": GENERATOR_VERSION,
        "config": {"settings": settings.to_dict(), "scoops_per_episode": scoops, "section_m": section_m,
                   "approach_lead_s": APPROACH_LEAD_S, "wall_below_ground_m": WALL_BELOW_GROUND_M,
                   "repose_calibration": {str(c): [list(r) for r in t]
                                          for c, t in repose_calibration(settings.spacing_m).items()},
                   "path_style": asdict(LEVEL_CROWD_STYLE),
                   "materials": {k: mpm_material(m, spacing_m=settings.spacing_m).to_dict()
                                 for k, m in MATERIALS.items()}},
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


@dataclass
class _BatchState:
    """Where a batch of episodes (one per scene environment) stands; saved after every scoop."""

    ids: list[int]
    grids: list[HeightGrid]  # the section grid of each pile (the maps are read on it)
    samples: list[list[dict]]  # the written-to-be samples of each episode
    anchors: list[np.ndarray]  # the face anchor of each pile (world, m)
    rngs: list[np.random.Generator]
    next_scoop: int
    ended: set[int]  # environments whose episode has ended (particles through the ground)
    meta: dict

    def save(self, path: Path, scene: MpmScene) -> None:
        self.meta.update(scoop=self.next_scoop, anchors=[a.tolist() for a in self.anchors],
                         rng=[r.bit_generator.state for r in self.rngs], ended=sorted(self.ended))
        _save_batch(path, scene, self.meta, self.samples)


def _start_batch(batch: list[EpisodeSpec], scene: MpmScene, sections: list[tuple[HeightGrid, np.ndarray]],
                 path: Path | None, *, seed: int, log: Callable[[str], None]) -> _BatchState:
    """The batch resumed from its checkpoint at ``path``, or its piles settled for a fresh start (always,
    without ``path``)."""
    ids = [s.episode for s in batch]
    grids = [g for g, _ in sections]
    saved = None if path is None else _load_batch(path, len(batch))
    if saved is not None and saved[0].get("ids") == ids:
        meta, samples = saved
        scene.load_checkpoint(path / "scene.npz")
        rngs = [np.random.default_rng() for _ in batch]
        for r, st in zip(rngs, meta["rng"], strict=True):
            r.bit_generator.state = st
        log(f"mpm: resuming episodes {ids} at scoop {int(meta['scoop'])}")
        anchors = [np.array(a) for a in meta["anchors"]]
        return _BatchState(ids, grids, samples, anchors, rngs, int(meta["scoop"]), set(meta.get("ended", [])),
                           meta)
    scene.settle()
    return _BatchState(ids, grids, [[] for _ in batch], [a for _, a in sections],
                       [np.random.default_rng([seed, s.episode]) for s in batch], 0, set(), {"ids": ids})


def _scoop_batch(scene: MpmScene, st: _BatchState, k: int, *, scoops: int, bucket: Bucket,
                 settings: SolverSettings, roi: str, show: bool, t_wall: float,
                 log: Callable[[str], None]) -> None:
    """Scoop ``k`` of every running episode of the batch, simulated together; samples kept in ``st``."""
    from wam.progress import progress_bar

    # A pile cannot leave a finalized Newton model: an ended episode's pile only settles.
    plans = [None if e in st.ended else
             choose_action(surface(scene, e, st.grids[e]), st.anchors[e], st.rngs[e], bucket=bucket)
             for e in range(len(st.ids))]
    trimmed = [None if p is None else trim_approach(p[1].trajectory) for p in plans]
    steps = max(math.ceil((tr.t_s[-1] - tr.t_s[0]) / settings.dt_s) for tr in trimmed if tr is not None)
    # The remaining ratio is MinSlope's "initial minus loaded" over the initial: only a load removes
    # particles, so it is the active share of the pile's particles. (A ratio of top-surface volumes is
    # not: the bucket loosens the surface, which then stands higher, and one CPU episode read 1.01
    # after its first scoop.)
    remaining = scene.remaining_fractions()
    with progress_bar(total=steps, disable=not show, unit="step", leave=False,
                      desc=f"episodes {st.ids} scoop {k + 1}/{scoops}") as bar:
        outcomes = run_scoops(scene, trimmed, st.grids, progress=bar.update)
    for e, (plan, oc) in enumerate(zip(plans, outcomes, strict=True)):
        if plan is None:
            continue
        action, scoop = plan
        if oc.leaked_particles:
            # Particles fell through the ground plane: the post-scoop map is wrong, and so would every
            # later scoop of this pile be. The episode ends with its last good scoop; the leaked
            # particles leave the model.
            scene.remove(e, np.flatnonzero(below_ground_mask(scene, e)))
            st.ended.add(e)
            log(f"mpm: episode {st.ids[e]} scoop {k + 1}/{scoops}: {oc.leaked_particles} particles "
                f"fell through the ground; the episode ends with {len(st.samples[e])} scoops")
            continue
        oc.trajectory = scoop.trajectory  # the full path (ROI frame, sweep) goes in the sample
        st.samples[e].append(outcome_sample(oc, bucket=bucket, action=action, episode=st.ids[e], step=k,
                                            remaining_ratio=remaining[e], spec=roi))
        if scoop.face_found:
            st.anchors[e] = scoop.b_xy.copy()
        log(f"mpm: episode {st.ids[e]} scoop {k + 1}/{scoops}: loaded {oc.loaded_volume_m3:.2f} m^3 "
            f"({oc.removed_particles} particles), sim {oc.sim_time_s:.1f} s, "
            f"wall {time.time() - t_wall:.0f} s")
    st.next_scoop = k + 1


def _stack_batch(batch: list[EpisodeSpec], st: _BatchState,
                 log: Callable[[str], None]) -> list[tuple[EpisodeSpec, dict[str, np.ndarray] | None]]:
    """The batch's episodes as stacked sample arrays (None: an episode with no good scoop)."""
    episodes = []
    for s, rows in zip(batch, st.samples, strict=True):
        if not rows:
            log(f"mpm: episode {s.episode} has no good scoop and is not written")
        episodes.append((s, {name: np.stack([r[name] for r in rows]) for name in rows[0]} if rows else None))
    return episodes


@dataclass(frozen=True)
class _BatchTask:
    """One batch of episodes simulated together in one scene: a task, here or on a Dask worker."""

    specs: list[EpisodeSpec]
    scoops: int
    device: str
    settings: SolverSettings
    seed: int
    section_m: float
    roi: str
    bucket: Bucket
    checkpoint: Path | None  # where the batch is checkpointed after every scoop (None: nowhere)
    show: bool
    log: Callable[[str], None]
    t_wall: float


def _run_batch(task: _BatchTask) -> tuple[list[tuple[EpisodeSpec, dict[str, np.ndarray] | None]], list[int]]:
    """Simulate a batch's episodes (resuming its checkpoint); returns them stacked and the particles
    of each pile."""
    batch, bucket = task.specs, task.bucket
    ids = [s.episode for s in batch]
    sections = [pile_section(s, section_m=task.section_m, bucket=bucket) for s in batch]
    materials = [mpm_material(s.material, spacing_m=task.settings.spacing_m) for s in batch]
    scene = MpmScene([g for g, _ in sections], material=materials,
                     settings=task.settings, bucket=bucket, device=task.device, seed=task.seed + ids[0],
                     walls=True)
    particles = [scene.envs[e].count for e in range(len(batch))]
    st = _start_batch(batch, scene, sections, task.checkpoint, seed=task.seed, log=task.log)
    for k in range(st.next_scoop, task.scoops):
        if len(st.ended) == len(batch):
            break
        _scoop_batch(scene, st, k, scoops=task.scoops, bucket=bucket, settings=task.settings, roi=task.roi,
                     show=task.show, t_wall=task.t_wall, log=task.log)
        if task.checkpoint is not None:
            st.save(task.checkpoint, scene)
    return _stack_batch(batch, st, task.log), particles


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
    scheduler: str | None = None,
    max_in_flight: int | None = None,
    log: Callable[[str], None] | None = None,
    progress: bool | None = None,
) -> dict[str, Any]:
    """Simulate ``episodes`` x ``scoops`` MPM scoops and write them to the store at ``out``.

    Episodes run ``envs`` at a time in one scene; a batch is checkpointed after every scoop beside
    the store (``<out>.ckpt``), so a killed run resumes at its last scoop. With ``scheduler`` (a Dask
    address or ``local[:N]``, see :func:`wam.datagen.executors.open_executor`) every batch is a task
    on the cluster, pinned to a GPU worker on a CUDA device, without checkpoints (a killed run resumes
    at the first batch not stored); the store is the same as this process's. Returns a summary:
    samples written, simulated and wall seconds, particles per pile.
    """
    out = Path(out)
    refuse_other_version(out, generator="wam.datagen.mpm", version=GENERATOR_VERSION, name="MPM",
                         changed="different maps and physics")
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    ckpt_root = out.with_name(out.name + ".ckpt")
    t_wall = time.time()
    written = 0
    particles: dict[int, int] = {}
    # The workers start before the store is opened: an unreachable scheduler leaves nothing behind.
    with open_executor(scheduler=scheduler, max_in_flight=max_in_flight, resources=device_resources(device),
                       log=log) as executor:
        writer = StoreWriter(out, domain="mpm", roi_cells=roi_spec(roi).cells,
                             bucket_capacity_m3=bucket.heaped_capacity_m3, tau_h_m=MPM_TAU_H_M,
                             provenance=_provenance(settings, seed=seed, scoops=scoops, envs=envs,
                                                    device=device, section_m=section_m))
        with writer:
            done = writer.committed_episodes
            todo = [s for s in episode_specs(episodes, seed=seed) if s.episode not in done]
            buffer = EpisodeReorderBuffer(writer, [s.episode for s in todo])

            def checkpoint(specs: list[EpisodeSpec]) -> Path | None:
                # A task on a cluster keeps no checkpoint (its worker may not see this filesystem): a
                # killed run resumes at the first batch not stored.
                return None if scheduler else ckpt_root / ("batch_" + "_".join(str(s.episode) for s in specs))

            tasks = [_BatchTask(todo[b0:b0 + envs], scoops, device, settings, seed, section_m, roi, bucket,
                                checkpoint(todo[b0:b0 + envs]), progress is not False and not scheduler, log,
                                t_wall)
                     for b0 in range(0, len(todo), envs)]
            for task_episodes, counts in executor.map(_run_batch, tasks):
                for (spec, stacked), count in zip(task_episodes, counts, strict=True):
                    particles[spec.episode] = count
                    if stacked is None:
                        buffer.skip(spec.episode)
                    else:
                        buffer.push(spec.episode, stacked, context=spec.context(), split=spec.split)
                        written += len(stacked["volume"])
                path = checkpoint([spec for spec, _ in task_episodes])
                if path is not None:  # in this process a batch's episodes are stored as it returns
                    shutil.rmtree(path, ignore_errors=True)
            buffer.flush()
    if ckpt_root.exists() and not any(ckpt_root.iterdir()):
        ckpt_root.rmdir()
    return {"samples": written, "episodes": len(todo), "wall_s": time.time() - t_wall,
            "particles_per_pile": [particles[e] for e in sorted(particles)]}
