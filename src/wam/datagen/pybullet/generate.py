"""``wam generate chrono-style``: pybullet sphere episodes written as Chrono output folders (and a store).

One process per episode simulates it and writes its run folder ``<out>/episode_NNNNNN/`` (built in a
hidden sibling and renamed into place, so a folder exists only complete); with ``store`` the parent
converts each finished folder with :mod:`wam.adapters.chrono` and appends it in episode order
as folders complete, so the bytes do not depend on ``workers``. A killed
run resumes: complete folders are not simulated again, committed episodes not converted again, and an
episode the store holds is not simulated again even when its folders are gone (frames take ~15 MB a
scoop in gpu-csv; they may be deleted once converted).
Episodes, splits (pile-geometry disjoint) and materials are those of the MPM domain
(:func:`wam.datagen.particle_piles.episode_specs`).
"""

from __future__ import annotations

import multiprocessing as mp
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from dataclasses import asdict
from pathlib import Path

import yaml

import wam
from wam.adapters.chrono import ChronoReport, convert_run, load_profile, store_writer
from wam.datagen.episodes import EpisodeSpec
from wam.datagen.particle_piles import episode_specs
from wam.errors import InputError
from wam.geometry.bucket import DEFAULT_BUCKET

from .episode import SUFFIX, SimConfig, simulate_episode
from .materials import PACKING_FRACTION, REPOSE_CALIBRATION

__all__ = ["PROFILE_NAME", "generate_chrono_style", "run_profile"]

PROFILE_NAME = "profile.yaml"


def run_profile(config: SimConfig, fmt: str) -> dict:
    """The Chrono profile overrides that read this simulator's folders (written as ``<out>/profile.yaml``)."""
    return {"particles": {"pattern": f"step*{SUFFIX[fmt]}", "format": fmt, "radius": config.radius_m},
            "frame_dt_s": config.frame_dt_s, "packing_fraction": PACKING_FRACTION}


def _folder(out: Path, eid: int) -> Path:
    return out / f"episode_{eid:06d}"


def _work(args) -> tuple[int, float]:
    spec, scoops, config, formats, outs = args
    t0 = time.perf_counter()
    tmps = {f: o.with_name(f".{o.name}.tmp") for f, o in zip(formats, outs, strict=True)}
    for t in tmps.values():
        shutil.rmtree(t, ignore_errors=True)
    simulate_episode(spec, scoops=scoops, config=config, folders=tmps, bucket=DEFAULT_BUCKET)
    for fmt, o in zip(formats, outs, strict=True):
        tmps[fmt].replace(o)
    return spec.episode, time.perf_counter() - t0


def _results(jobs: list, workers: int) -> Iterator[tuple[int, float]]:
    if workers <= 1 or len(jobs) <= 1:
        for j in jobs:
            yield _work(j)
        return
    ctx = mp.get_context("spawn" if sys.platform == "darwin" else "fork")
    with ctx.Pool(processes=int(workers), maxtasksperchild=1) as pool:  # one process per episode
        yield from pool.imap_unordered(_work, jobs, chunksize=1)


def generate_chrono_style(out: str | Path | Sequence[str | Path], *, formats: str | Sequence[str] = "gpu-csv",
                          episodes: int, scoops: int, store: str | Path | None = None, seed: int = 0,
                          workers: int = 1, config: SimConfig | None = None,
                          log=None) -> dict:
    """Simulate ``episodes`` x ``scoops`` scoops into Chrono run folders under ``out`` (one root per format).

    ``formats`` may name several formats (with as many ``out`` roots): each episode is simulated once
    and written in all of them. ``store`` converts the first root's folders into a sample store.
    Returns a summary (episodes simulated, scoops stored, wall seconds, simulation seconds per episode).
    """
    formats = [formats] if isinstance(formats, str) else list(formats)
    outs = [Path(out)] if isinstance(out, str | Path) else [Path(o) for o in out]
    if len(outs) != len(formats):
        raise InputError(f"generate chrono-style: {len(formats)} formats need as many output folders")
    for f in formats:
        if f not in SUFFIX:
            raise InputError(f"generate chrono-style: unknown format {f!r} (one of {', '.join(SUFFIX)})")
    config = config or SimConfig(spread=0.1 if formats == ["deme-csv"] else 0.0)
    if not 0.0 <= config.spread < 1.0:
        raise InputError(f"generate chrono-style: the radius spread must lie in [0, 1), got {config.spread}")
    if config.spread and any(f.startswith("gpu") for f in formats):
        raise InputError("generate chrono-style: Chrono::GPU output has one sphere radius; the gpu formats "
                         "need spread 0")
    if episodes < 1 or scoops < 1 or workers < 1:
        raise InputError("generate chrono-style: --episodes, --scoops and --workers must be at least 1")
    log = log or (lambda msg: print(msg, file=sys.stderr, flush=True))
    for o, fmt in zip(outs, formats, strict=True):
        o.mkdir(parents=True, exist_ok=True)
        (o / PROFILE_NAME).write_text(yaml.safe_dump(run_profile(config, fmt), sort_keys=False))
    specs: list[EpisodeSpec] = episode_specs(episodes, seed=seed)
    writer = None
    profile = load_profile(outs[0] / PROFILE_NAME)
    if store is not None:
        prov = {"generator": "wam generate chrono-style", "version": wam.__version__, "seed": int(seed),
                "config": {"profile": profile.raw, "sim": asdict(config), "scoops": scoops,
                           "repose_calibration": [list(r) for r in REPOSE_CALIBRATION]},
                "simulator": {"name": "pybullet", "version": _pybullet_version()}}
        writer = store_writer(Path(store), profile, provenance=prov)
    # Episodes are converted in id order as their folders complete (any worker order, same bytes).
    done = set() if writer is None else writer.committed_episodes
    todo = [s for s in specs
            if s.episode not in done and not all(_folder(o, s.episode).exists() for o in outs)]
    jobs = [(s, scoops, config, formats, [_folder(o, s.episode) for o in outs]) for s in todo]
    order = [] if writer is None else [s.episode for s in specs if s.episode not in done]
    ready = {s.episode for s in specs} - {s.episode for s in todo}
    t0 = time.perf_counter()
    sim_s: list[float] = []
    report = ChronoReport(str(store), [str(o) for o in outs])
    stored = 0

    def drain() -> None:
        nonlocal stored
        while order and order[0] in ready:
            eid = order.pop(0)
            samples, side = convert_run(_folder(outs[0], eid), profile=profile, episode=eid, report=report)
            if samples is None:
                log(f"chrono-style: episode {eid}: no scoop converted, not stored")
                continue
            writer.append_episode(eid, samples, context=side.get("context"), split=side.get("split"))
            stored += len(samples["step"])

    try:
        drain()
        for eid, seconds in _results(jobs, workers):
            sim_s.append(seconds)
            log(f"chrono-style: episode {eid} simulated in {seconds:.0f} s")
            ready.add(eid)
            drain()
    finally:
        if writer is not None:
            writer.close()
    return {"episodes": len(specs), "simulated_episodes": len(todo), "scoops_stored": stored,
            "wall_s": time.perf_counter() - t0, "sim_s_per_episode": sim_s,
            "skipped": [s.reason for s in report.skipped]}


def _pybullet_version() -> str:
    from importlib.metadata import version

    return version("pybullet")
