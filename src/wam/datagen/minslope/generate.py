"""``wam generate minslope``: simulate episodes with the behaviour policy and write a sample store.

Episodes are planned up front from the seed: episode ``i`` gets its split from a fixed pattern of 20
(14 train, 3 val, 3 test, interleaved so that small runs hold every split), a pile geometry of that
split (so splits are geometry-disjoint: the split of an episode is its geometry's split), a
material, and its own seed from ``SeedSequence([seed, i])``.
Worker processes (local, or Dask workers with ``scheduler``; see :mod:`wam.datagen.executors`)
simulate whole episodes, convert them to samples (the shared geometry core) and cast, check and digest
them for the store (:func:`wam.schemas.store.prepare_episode`); one writer appends them in episode-id
order (:class:`wam.schemas.store.EpisodeReorderBuffer`), so the same seed gives
identical arrays whatever the number or kind of workers, and a killed run resumes by skipping the
committed episodes. The provenance records :data:`GENERATOR_VERSION`, which changes
whenever the simulator's physics does; a store written by another version is never resumed.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

import wam
from wam.adapters.minslope import MINSLOPE_TAU_H_M, record_samples, scoop_record
from wam.datagen.episodes import EpisodeSpec
from wam.datagen.executors import open_executor, tick
from wam.datagen.minslope.behaviour import BehaviourPolicy, volume_stratum
from wam.datagen.minslope.env import MinSlopeEnv
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.minslope.piles import geometries
from wam.datagen.versions import refuse_other_version
from wam.errors import InputError
from wam.geometry.bucket import Bucket
from wam.geometry.roi import roi_spec

__all__ = [
    "GENERATOR_VERSION", "GenerateConfig", "episode_specs", "generate", "simulate_episode",
]

# Version of the MinSlope physics in the samples (2: synchronous one-angle relaxation without
# coarse levels, per-material fill factors up to 1.1 of heaped capacity). Stores before it have none.
GENERATOR_VERSION = 2

# Split of episode i: 14 of every 20 train, 3 val, 3 test.
_SPLIT_PATTERN = tuple(
    "val" if i in (1, 8, 15) else "test" if i in (3, 10, 17) else "train" for i in range(20)
)


@dataclass(frozen=True)
class GenerateConfig:
    """What a dataset run simulates (stored in the provenance).

    Attributes:
        episodes: Number of episodes.
        seed: Master seed.
        roi: ROI preset or cell count (5 -> roi5, 10 -> roi10, 60 -> global60).
        max_scoops: Scoops per episode at most (episodes also end at 10 % residual).
        policy_mix: Fraction of uniform admissible actions in the behaviour policy.
    """

    episodes: int
    seed: int = 0
    roi: str = "roi10"
    max_scoops: int = 300
    policy_mix: float = 0.3

    def __post_init__(self):
        if self.episodes < 1:
            raise InputError(f"--episodes must be >= 1, got {self.episodes}")
        if self.max_scoops < 1:
            raise InputError(f"--max-scoops must be >= 1, got {self.max_scoops}")
        if not 0.0 <= self.policy_mix <= 1.0:
            raise InputError(f"--policy-mix must lie in [0, 1], got {self.policy_mix}")
        object.__setattr__(self, "roi", _roi_name(self.roi))


def _roi_name(roi) -> str:
    key = str(roi).strip().lower()
    aliases = {"5": "roi5", "10": "roi10", "60": "global60"}
    key = aliases.get(key, key)
    roi_spec(key)  # raises InputError for unknown names
    return key


def episode_specs(config: GenerateConfig) -> list[EpisodeSpec]:
    """The deterministic episode plan of ``config``."""
    counters = {"train": 0, "val": 0, "test": 0}
    mats = list(MATERIALS)
    out = []
    for i in range(config.episodes):
        split = _SPLIT_PATTERN[i % len(_SPLIT_PATTERN)]
        k = counters[split]
        counters[split] += 1
        n_geo = len(geometries(split))
        seed = int(np.random.SeedSequence([config.seed, i]).generate_state(1)[0])
        # Materials advance once per sweep over the split's geometries: every pair gets covered.
        pile = geometries(split)[k % n_geo]
        out.append(EpisodeSpec(i, split, pile, MATERIALS[mats[(k + k // n_geo) % len(mats)]], seed))
    return out


def simulate_episode(
    spec: EpisodeSpec, config: GenerateConfig
) -> tuple[int, dict, dict, str, int, dict[str, float]]:
    """Run one episode and convert it: (episode id, samples, context, split, scoops, CPU seconds).

    The CPU seconds (``time.process_time`` of this process) are split by stage: ``simulate``
    (pile build, cut and relaxation), ``policy`` (the behaviour policy's planning) and ``convert``
    (the samples); they are measurements, not data, and never reach the store.
    """
    clock = time.process_time
    t0 = clock()
    pile, material = spec.pile, spec.material
    bucket = Bucket()
    env = MinSlopeEnv(pile, material, seed=spec.seed, bucket=bucket, max_scoops=config.max_scoops)
    policy = BehaviourPolicy(uniform_fraction=config.policy_mix)
    rng = np.random.default_rng([spec.seed, 1])
    # Each scoop keeps only the windows of its two 300 x 300 terrains under the ROI (an episode of
    # 300 scoops would otherwise hold 430 MB of grids), and the episode converts in one batch.
    records = []
    t_policy = t_convert = 0.0
    while not env.done:
        ta = clock()
        action, _ = policy(env, rng)
        tb = clock()
        result = env.step(action)
        tc = clock()
        records.append(scoop_record(result, spec=config.roi))
        t_policy += tb - ta
        t_convert += clock() - tc
        tick()  # the progress line advances per scoop, not per episode
    ta = clock()
    samples = record_samples(records, episode=spec.episode, bucket=bucket, spec=config.roi)
    t_convert += clock() - ta
    cpu = {"simulate": (clock() - t0) - t_policy - t_convert, "policy": t_policy, "convert": t_convert}
    context = {
        "pile": pile.name,
        "family": pile.family,
        "pile_volume_m3": float(env.initial_volume_m3),
        "material": material.name,
        "bulk_density_kg_m3": material.bulk_density_kg_m3,
        "cohesion_pa": material.cohesion_pa,
        "repose_angle_deg": material.repose_angle_deg,
        "seed": int(spec.seed),
        "scoops": len(records),
        "success": bool(env.success),
        "final_remaining_ratio": float(env.remaining_ratio),
    }
    return spec.episode, samples, context, spec.split, len(records), cpu


def _work(args):
    """One episode simulated and made ready for the store here, in the worker (see
    :func:`wam.schemas.store.prepare_episode`), so the single writer only appends it."""
    from wam.schemas.store import prepare_episode

    spec, config, capacity_m3, where = args
    eid, samples, context, split, n, cpu = simulate_episode(spec, config)
    t0 = time.process_time()
    prepared = prepare_episode(samples, eid, roi_cells=roi_spec(config.roi).cells,
                               bucket_capacity_m3=capacity_m3, where=f"{where}: episode {eid}")
    return eid, prepared, context, split, n, {**cpu, "check": time.process_time() - t0}


def generate(
    out: str | Path, config: GenerateConfig, *, workers: int = 1, scheduler: str | None = None,
    max_in_flight: int | None = None, progress: bool | None = None, batch: int = 4
) -> dict:
    """Simulate ``config`` into the store ``out`` (resuming it if present); returns a summary.

    Episodes run in ``workers`` local processes, or as tasks on the Dask ``scheduler`` (an address or
    ``local[:N]``, see :func:`wam.datagen.executors.open_executor`, which also says what
    ``max_in_flight`` bounds); the store is the same either way.
    """
    from wam.progress import progress_bar
    from wam.schemas.store import EpisodeReorderBuffer, SampleStore, StoreWriter

    spec = roi_spec(config.roi)
    bucket = Bucket()
    refuse_other_version(out, generator="wam.datagen.minslope", version=GENERATOR_VERSION, name="MinSlope",
                         changed="different physics")
    provenance = {
        "generator": "wam.datagen.minslope",
        "generator_version": GENERATOR_VERSION,
        "wam_version": wam.__version__,
        "config": asdict(config),
        "seed": int(config.seed),
    }
    # The workers start before the store is opened: an unreachable scheduler leaves nothing behind.
    with open_executor(workers=workers if config.episodes > 1 else 1, scheduler=scheduler,
                       max_in_flight=max_in_flight, log=None if progress is False else print) as executor:
        writer = StoreWriter(
            out,
            domain="minslope",
            roi_cells=spec.cells,
            bucket_capacity_m3=bucket.heaped_capacity_m3,
            tau_h_m=MINSLOPE_TAU_H_M,
            provenance=provenance,
        )
        specs = episode_specs(config)
        buffer = EpisodeReorderBuffer(writer, [s.episode for s in specs], batch=batch)
        todo = [s for s in specs if s.episode in set(buffer.pending)]
        bar = progress_bar(
            total=len(todo) * config.max_scoops,
            unit="scoop",
            desc="minslope",
            disable=progress is False,
            dynamic_ncols=True,
        )
        t0 = time.perf_counter()
        scoops = 0
        cpu = {"simulate": 0.0, "policy": 0.0, "convert": 0.0, "check": 0.0, "write": 0.0}
        tasks = [(s, config, bucket.heaped_capacity_m3, str(out)) for s in todo]
        try:
            with _follow(executor, bar):
                for eid, samples, context, split, n, stage_cpu in executor.map(_work, tasks):
                    tw = time.process_time()
                    buffer.push(eid, samples, context=context, split=split)
                    cpu["write"] += time.process_time() - tw
                    for stage, seconds in stage_cpu.items():
                        cpu[stage] += seconds
                    scoops += n
                    bar.total -= config.max_scoops - n
                    if executor.ticks is None:
                        bar.update(n)
            tw = time.process_time()
            buffer.flush()
            cpu["write"] += time.process_time() - tw
        finally:
            bar.close()
            writer.close()
        elapsed = time.perf_counter() - t0  # the workers' start and stop are not generation time
    store = SampleStore.open(out)
    volumes = store.read("volume")
    strata = np.bincount(volume_stratum(volumes, bucket.heaped_capacity_m3), minlength=5) / max(
        len(volumes), 1
    )
    return {
        "episodes": len(specs),
        "simulated_episodes": len(todo),
        "scoops": scoops,
        "samples": len(store),
        "seconds": elapsed,
        "scoops_per_s": scoops / elapsed if elapsed > 0 else float("nan"),
        "cpu_s": cpu,
        "strata": strata.tolist(),
    }


@contextmanager
def _follow(executor, bar, *, every_s: float = 0.25) -> Iterator[None]:
    """Move ``bar`` to the executor's scoop count while the block runs (when the executor counts)."""
    if executor.ticks is None:
        yield
        return
    stop = threading.Event()

    def sync() -> None:
        bar.update(executor.ticks - bar.n)

    def follow() -> None:
        while not stop.wait(every_s):
            sync()

    thread = threading.Thread(target=follow, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        sync()


