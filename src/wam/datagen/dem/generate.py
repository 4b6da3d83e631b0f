"""``wam generate dem``: episodes of Warp-DEM scoops on MinSlope pile sections, into a sample store.

The episodes, sections, splits and actions are those of every particle domain
(:func:`wam.datagen.particle_piles.episode_specs`, :func:`~wam.datagen.particle_piles.pile_section`,
:func:`~wam.datagen.particle_piles.choose_action`): only the simulator differs. Episodes run in batches
of ``envs`` piles simulated together; an episode is appended to the store (atomically) when its
scoops are done, so a killed run resumes at the first batch not yet stored, and the same seed gives
the same store. Batches run in this process or as tasks on a Dask cluster (``scheduler``), with the
same store either way. With ``usd_out`` every episode is also written as a USD stage
(:func:`wam.adapters.isaac.write_episode_stage`) that ``wam convert isaac`` turns back into the same
samples. The provenance records :data:`GENERATOR_VERSION`; a store written by another version is never
resumed.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wam.adapters.core import make_sample
from wam.adapters.isaac.write import write_episode_stage
from wam.datagen.episodes import EpisodeSpec
from wam.datagen.executors import device_resources, open_executor
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.particle_paths import LEVEL_CROWD_STYLE
from wam.datagen.particle_piles import choose_action, episode_specs, pile_section, trim_approach
from wam.datagen.versions import refuse_other_version
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import GridSpec
from wam.geometry.roi import roi_spec
from wam.schemas.store import EpisodeReorderBuffer, StoreWriter

from .materials import dem_material
from .scene import RADIUS_SPREAD, DemScene
from .scoop import run_scoops, surface

__all__ = ["DEM_TAU_H_M", "GENERATOR_VERSION", "generate_dem"]

DEM_TAU_H_M = 0.1  # changed-region threshold [m]: a sphere's radius at the GPU setting
# Version of the DEM samples' maps and labels (2: bank-volume maps at the label's packing fraction,
# whose drop closes on the loaded volume, instead of top-surface maps; stores written before have
# none and count as 1).
GENERATOR_VERSION = 2


def _provenance(*, seed: int, scoops: int, envs: int, device: str, section_m: float, radius_m: float,
                settle_s: float) -> dict[str, Any]:
    import warp as wp

    return {
        "generator": "wam.datagen.dem",
        "generator_version": GENERATOR_VERSION,
        "config": {"radius_m": radius_m, "radius_spread": RADIUS_SPREAD, "scoops_per_episode": scoops,
                   "section_m": section_m, "settle_s": settle_s, "path_style": asdict(LEVEL_CROWD_STYLE),
                   "materials": {k: dem_material(k).to_dict() for k in MATERIALS}},
        "seed": int(seed),
        "simulator": {"name": "wam.datagen.dem (Warp spring-dashpot DEM)", "warp": str(wp.config.version),
                      "device": device, "envs": envs},
    }


@dataclass(frozen=True)
class _BatchTask:
    """One batch of episodes simulated together in one scene: a task, here or on a Dask worker."""

    specs: list[EpisodeSpec]
    scoops: int
    device: str
    radius_m: float
    seed: int
    section_m: float
    roi: str
    settle_s: float
    usd_out: Path | None
    bucket: Bucket
    show: bool
    log: Callable[[str], None]
    t_wall: float


@dataclass
class _BatchResult:
    """A batch's episodes (spec, stacked samples, context) and what its summary counts."""

    episodes: list[tuple[EpisodeSpec, dict[str, np.ndarray], dict[str, Any]]]
    particles: list[int]  # spheres of each pile
    particle_steps: int
    closure: list[tuple[float, float]]  # (loaded volume, map volume drop) of each scoop [m^3]


def _run_batch(task: _BatchTask) -> _BatchResult:
    """Simulate a batch's episodes (and write their USD stages when asked)."""
    from tqdm import tqdm

    batch, bucket, log, seed = task.specs, task.bucket, task.log, task.seed
    sections = [pile_section(s, section_m=task.section_m, bucket=bucket) for s in batch]
    grids = [g for g, _ in sections]
    anchors = [a for _, a in sections]
    scene = DemScene(grids, material=[dem_material(s.material) for s in batch], radius_m=task.radius_m,
                     bucket=bucket, device=task.device, seed=seed * 1_000_003 + batch[0].episode)
    particles = [env.count for env in scene.envs]
    rngs = [np.random.default_rng([seed, s.episode]) for s in batch]
    scene.settle(max_time_s=task.settle_s)
    samples: list[list[dict]] = [[] for _ in batch]
    drafts: list[list[dict]] = [[] for _ in batch]
    records: list[list[dict]] = [[] for _ in batch]
    particle_steps, closure = 0, []
    for k in range(task.scoops):
        plans = [choose_action(surface(scene, e, grids[e]), anchors[e], rngs[e], bucket=bucket)
                 for e in range(len(batch))]
        remaining = scene.remaining_fractions()
        steps0 = scene.steps
        ids = [s.episode for s in batch]
        with tqdm(disable=not task.show, desc=f"dem episodes {ids} scoop {k + 1}", leave=False) as bar:
            outcomes = run_scoops(scene, [trim_approach(p[1].trajectory) for p in plans], grids,
                                  settle_s=task.settle_s, keep_frames=task.usd_out is not None,
                                  progress=bar.update)
        particle_steps += (scene.steps - steps0) * scene.particle_count
        for e, ((action, path), oc) in enumerate(zip(plans, outcomes, strict=True)):
            sample = make_sample(oc.pre, oc.post, path.trajectory, bucket=bucket, spec=task.roi,
                                 volume_m3=oc.loaded_volume_m3, action=action,
                                 episode=batch[e].episode, step=k, remaining_ratio=remaining[e])
            samples[e].append(sample)
            drafts[e].append(oc.draft_summary())
            if task.usd_out is not None:
                records[e].append({"trajectory": path.trajectory, "frames": oc.frames})
            drop = _map_volume_drop(oc.pre, oc.post)
            closure.append((oc.loaded_volume_m3, drop))
            if path.face_found:
                anchors[e] = path.b_xy.copy()
            log(f"dem: episode {batch[e].episode} scoop {k + 1}/{task.scoops}: loaded "
                f"{oc.loaded_volume_m3:.2f} m^3 ({oc.removed_particles} spheres), map drop "
                f"{drop:.2f} m^3, peak draft {drafts[e][-1]['peak_n'] / 1e3:.1f} kN, "
                f"wall {time.time() - task.t_wall:.0f} s")
    episodes = []
    for e, spec in enumerate(batch):
        if task.usd_out is not None:
            write_episode_stage(task.usd_out / f"episode_{spec.episode:05d}.usda", records[e],
                                radii_m=scene.radii(e, active_only=False), grid=GridSpec.of(grids[e]),
                                packing_fraction=scene.materials[e].packing_fraction, bucket=bucket,
                                episode=spec.episode, split=spec.split, context=spec.context())
        stacked = {name: np.stack([r[name] for r in samples[e]]) for name in samples[e][0]}
        episodes.append((spec, stacked, {**spec.context(), "draft_force": drafts[e]}))
    return _BatchResult(episodes, particles, particle_steps, closure)


def generate_dem(out: str | Path, *, episodes: int, scoops: int, device: str = "cpu", radius_m: float = 0.1,
                 envs: int = 1, seed: int = 0, section_m: float = 12.0, roi: str = "roi10",
                 settle_s: float = 3.0, usd_out: str | Path | None = None, bucket: Bucket = DEFAULT_BUCKET,
                 scheduler: str | None = None, max_in_flight: int | None = None,
                 log: Callable[[str], None] | None = None, progress: bool | None = None) -> dict[str, Any]:
    """Simulate ``episodes`` x ``scoops`` DEM scoops and write them to the store at ``out``.

    With ``scheduler`` (a Dask address or ``local[:N]``, see
    :func:`wam.datagen.executors.open_executor`) every batch of ``envs`` piles is a task on the
    cluster, pinned to a GPU worker on a CUDA device; the store is the same as this process's, and
    ``usd_out`` is written by the workers (a folder they all see). Returns a summary: samples
    written, episodes simulated, wall seconds, particles per pile, particle-steps simulated.
    """
    out = Path(out)
    refuse_other_version(out, generator="wam.datagen.dem", version=GENERATOR_VERSION, name="DEM",
                         changed="different maps")
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    show = (sys.stderr.isatty() if progress is None else progress) and not scheduler
    t_wall = time.time()
    written, particle_steps, closure = 0, 0, []
    particles: dict[int, int] = {}
    # The workers start before the store is opened: an unreachable scheduler leaves nothing behind.
    with open_executor(scheduler=scheduler, max_in_flight=max_in_flight, resources=device_resources(device),
                       log=log) as executor:
        writer = StoreWriter(out, domain="dem", roi_cells=roi_spec(roi).cells,
                             bucket_capacity_m3=bucket.heaped_capacity_m3, tau_h_m=DEM_TAU_H_M,
                             provenance=_provenance(seed=seed, scoops=scoops, envs=envs, device=device,
                                                    section_m=section_m, radius_m=radius_m,
                                                    settle_s=settle_s))
        with writer:
            done = writer.committed_episodes
            todo = [s for s in episode_specs(episodes, seed=seed) if s.episode not in done]
            buffer = EpisodeReorderBuffer(writer, [s.episode for s in todo])
            tasks = [_BatchTask(todo[b0:b0 + envs], scoops, device, radius_m, seed, section_m, roi, settle_s,
                                None if usd_out is None else Path(usd_out), bucket, show, log, t_wall)
                     for b0 in range(0, len(todo), envs)]
            for result in executor.map(_run_batch, tasks):
                for (spec, stacked, context), count in zip(result.episodes, result.particles, strict=True):
                    particles[spec.episode] = count
                    buffer.push(spec.episode, stacked, context=context, split=spec.split)
                    written += len(stacked["volume"])
                particle_steps += result.particle_steps
                closure += result.closure
            buffer.flush()
    loaded = np.array([c[0] for c in closure]) if closure else np.zeros(0)
    drop = np.array([c[1] for c in closure]) if closure else np.zeros(0)
    return {"samples": written, "episodes": len(todo), "wall_s": time.time() - t_wall,
            "particles_per_pile": [particles[e] for e in sorted(particles)], "particle_steps": particle_steps,
            "loaded_m3": float(loaded.sum()), "map_drop_m3": float(drop.sum())}


def _map_volume_drop(pre, post) -> float:
    """Volume the map lost in a scoop [m^3] (the closure check of the loaded volume)."""
    d = np.nan_to_num(np.asarray(pre.z, float) - np.asarray(post.z, float))
    return float(d.sum() * pre.resolution_m**2)
