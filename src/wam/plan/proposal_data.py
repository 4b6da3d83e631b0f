"""Training transitions of the proposal model, simulated on the MinSlope training split.

The proposal model conditions on the whole workspace (where the pile is), which a local-ROI world-model
store does not keep. Rather than a 300 x 300 Global-60 store of every scoop, the transitions can be
simulated directly: one episode per training configuration (24 geometries x 4 materials), each scoop's
pre-scoop heights averaged to the model's 60 x 60 grid, with the executed action, the remaining ratio
before it and the loaded volume.

The behaviour is the MinSlope datasets' own (:class:`wam.datagen.minslope.behaviour.BehaviourPolicy`):
uniform admissible actions for coverage of the action box, and stratum-targeted heuristic actions so
every loaded-volume stratum is visited while the pile is depleted.
"""

from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.geometry.action import ACTION_DIM
from wam.plan.diffusion import CONDITION_CELLS, ProposalData, downsample_height
from wam.schemas.atomic_store import atomic_write

__all__ = [
    "load_transitions",
    "save_transitions",
    "simulate_episode",
    "simulate_training_data",
]


def simulate_episode(
    pile,
    material,
    seed: int,
    *,
    episode: int,
    max_scoops: int = 1600,
    explore: float = 0.3,
    cells: int = CONDITION_CELLS,
) -> dict[str, np.ndarray]:
    """Transitions of one behaviour episode (arrays ``height_m`` float16, ``action``, ``rho``,
    ``volume_m3``, ``episode``)."""
    from wam.datagen.minslope import MinSlopeEnv
    from wam.datagen.minslope.behaviour import BehaviourPolicy

    env = MinSlopeEnv(pile, material, seed=seed, max_scoops=max_scoops)
    behaviour = BehaviourPolicy(uniform_fraction=explore)
    rng = np.random.default_rng([seed, 0x5052])
    hs, acts, rhos, vols = [], [], [], []
    while not env.done:
        hs.append(downsample_height(env.heights, cells=cells).astype(np.float16))
        rhos.append(env.remaining_ratio)
        a, _ = behaviour(env, rng)
        res = env.step(a)
        acts.append(a)
        vols.append(res.volume_m3)
    n = len(acts)
    return {
        "height_m": np.asarray(hs).reshape(n, cells, cells),
        "action": np.asarray(acts).reshape(n, ACTION_DIM),
        "rho": np.asarray(rhos, float),
        "volume_m3": np.asarray(vols, float),
        "episode": np.full(n, episode, dtype=np.int64),
        "capacity_m3": np.full(n, env.capacity_m3),
    }


def _job(args):
    pile, material, seed, episode, max_scoops, explore = args
    import torch

    torch.set_num_threads(1)
    return simulate_episode(pile, material, seed, episode=episode, max_scoops=max_scoops, explore=explore)


def simulate_training_data(
    *,
    max_scoops: int = 1600,
    explore: float = 0.3,
    workers: int | None = None,
    seed: int = 0,
    limit: int | None = None,
    progress: bool | None = None,
) -> ProposalData:
    """Behaviour episodes on every training configuration (``limit`` caps their number, for tests)."""
    import multiprocessing as mp

    from wam.datagen.minslope import training_configurations
    from wam.progress import progress_bar

    configs = training_configurations()
    if limit is not None:
        configs = configs[:limit]
    jobs = [(p, m, seed + 1000 * i + 11, i, max_scoops, explore) for i, (p, m) in enumerate(configs)]
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs)))
    parts = []
    bar = progress_bar(
        total=len(jobs), desc="behaviour episodes", disable=(not progress) if progress is not None else None
    )
    if workers == 1:
        for j in jobs:
            parts.append(_job(j))
            bar.update(1)
    else:
        with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as pool:
            for part in pool.map(_job, jobs):
                parts.append(part)
                bar.update(1)
    bar.close()
    return _concat(parts)


def _concat(parts) -> ProposalData:
    cat = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return ProposalData(
        cat["height_m"], cat["action"], cat["rho"], cat["volume_m3"] / cat["capacity_m3"], cat["episode"]
    )


def save_transitions(data: ProposalData, path: str | Path) -> Path:
    """Cache transitions as ``.npz`` (written to a temporary name, then renamed)."""
    path = Path(path)
    atomic_write(path, lambda f: np.savez(
        f, height_m=data.height_m, action=data.action, rho=data.rho, fill=data.fill, episode=data.episode
    ))
    return path


def load_transitions(path: str | Path) -> ProposalData:
    path = Path(path)
    try:
        with np.load(path) as f:
            return ProposalData(f["height_m"], f["action"], f["rho"], f["fill"], f["episode"])
    except (OSError, KeyError, ValueError) as err:
        raise InputError(f"{path}: not a proposal transitions file ({err})") from err
