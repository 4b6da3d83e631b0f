"""Table V: every policy runs its own closed loop on the same test configurations and seeds.

The runner writes ``episodes.jsonl`` in ``out_dir``: one finished episode per line (the run resumes
from it: finished (policy, episode) pairs are not run again); the tables and plots are written from it
by :mod:`wam.plan.table_v`.

Episodes run in parallel over CPU worker processes (spawned, one torch thread each); a worker's models
run on the GPU when there is one, each decision's candidates predicted as one batch.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path

from wam.errors import InputError
from wam.plan.closed_loop import EpisodeResult, run_episode
from wam.plan.policies import POLICY_NAMES, POLICY_NEEDS
from wam.plan.table_v import write_outputs

__all__ = ["EvalSettings", "episode_env", "evaluate", "load_results"]


@dataclass(frozen=True)
class EvalSettings:
    """What every worker needs to rebuild the policies and the test episodes.

    Attributes:
        proposal: Proposal-model run directory (diffusion policies).
        world_model: World-model run directory (WM-ranked policies).
        sac: SAC run directory or ``.zip`` (the SAC policy).
        device: ``"auto"``, ``"cpu"`` or ``"cuda"``.
        episodes: Number of test configurations (the paper: 32).
        max_scoops: Scoop limit per episode (the paper: 1600).
        residual_threshold: Success threshold on the residual ratio (the paper: 0.10).
        lookahead: Options of ``wam-lookahead`` (:meth:`wam.plan.lookahead.LookaheadConfig.parse`).
        split: ``"test"`` (Table V) or ``"validation"`` (choosing options; never the test piles).
    """

    proposal: str | None = None
    world_model: str | None = None
    sac: str | None = None
    device: str = "auto"
    episodes: int = 32
    max_scoops: int = 1600
    residual_threshold: float = 0.10
    lookahead: str | None = None
    split: str = "test"


_WORKER: dict = {}


def _init_worker(settings: EvalSettings, threads: int) -> None:
    """Per-process set-up; ``threads`` 0 leaves torch's thread count alone."""
    import torch

    if threads > 0:
        torch.set_num_threads(threads)
    _WORKER.clear()
    _WORKER["settings"] = settings
    _WORKER["policies"] = {}


def episode_env(index: int, settings: EvalSettings):
    """The environment and episode seed of test configuration ``index``."""
    from wam.datagen.minslope import MinSlopeEnv, test_configurations, validation_configurations

    configs = _WORKER.setdefault("configs", {})
    key = (settings.split, settings.episodes)
    if key not in configs:
        make = validation_configurations if settings.split == "validation" else test_configurations
        configs[key] = make(n=settings.episodes)
    cfg = configs[key][index]
    pile, material, seed = _unpack_configuration(cfg)
    env = MinSlopeEnv(
        pile,
        material,
        seed=seed,
        max_scoops=settings.max_scoops,
        residual_threshold=settings.residual_threshold,
    )
    return env, int(seed)


def _unpack_configuration(cfg):
    if isinstance(cfg, (tuple, list)):
        return cfg[0], cfg[1], cfg[2]
    return cfg.pile, cfg.material, cfg.seed


def _run_task(policy: str, index: int) -> dict:
    from wam.plan.policies import make_policy

    settings: EvalSettings = _WORKER["settings"]
    pols = _WORKER["policies"]
    if policy not in pols:
        from wam.plan.lookahead import LookaheadConfig

        pols[policy] = make_policy(
            policy,
            proposal=settings.proposal,
            world_model=settings.world_model,
            sac=settings.sac,
            device=settings.device,
            lookahead=LookaheadConfig.parse(settings.lookahead),
        )
    env, seed = episode_env(index, settings)
    return run_episode(env, pols[policy], episode_seed=seed, episode=index, progress=False).to_dict()


def load_results(path: str | Path) -> list[EpisodeResult]:
    """The finished episodes of an ``episodes.jsonl`` (a truncated last line is ignored)."""
    path = Path(path)
    out = []
    if not path.is_file():
        return out
    for line in path.read_text().splitlines():
        try:
            out.append(EpisodeResult.from_dict(json.loads(line)))
        except (ValueError, TypeError):
            continue
    return out


def evaluate(
    policies: Sequence[str],
    *,
    out_dir: str | Path,
    settings: EvalSettings = EvalSettings(),
    workers: int | None = None,
    time_budget_s: float | None = None,
    progress: bool | None = None,
    log=print,
) -> dict:
    """Run (or resume) the closed-loop comparison and write its outputs; see the module docstring.

    ``time_budget_s`` stops submitting new episodes after that many seconds (finished episodes are
    kept; a later call resumes). Returns the Table V rows, the paired comparisons and ``complete``.
    """
    from wam.progress import progress_bar

    if settings.split not in ("test", "validation"):
        raise InputError(f"evaluation split must be 'test' or 'validation', got {settings.split!r}")
    unknown = [p for p in policies if p not in POLICY_NAMES]
    if unknown:
        raise InputError(f"unknown policies {unknown}: choose from {', '.join(POLICY_NAMES)}")
    for p in policies:
        for need in POLICY_NEEDS[p]:
            if getattr(settings, need) is None:
                flag = {"proposal": "--proposal", "world_model": "--world-model", "sac": "--sac"}[need]
                raise InputError(f"policy {p!r} needs {flag}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    journal = out / "episodes.jsonl"
    done = {(r.policy, r.episode) for r in load_results(journal)}
    # Episode-major order: every policy's episode i runs before episode i + 1, so a time-boxed run
    # leaves complete pairs.
    tasks = [(p, i) for i in range(settings.episodes) for p in policies if (p, i) not in done]
    workers = workers or os.cpu_count() or 1
    workers = max(1, min(workers, len(tasks))) if tasks else 1
    log(f"evaluate: {len(tasks)} episodes to run ({len(done)} already done) on {workers} worker(s)")
    t0 = time.perf_counter()
    if tasks:
        bar = progress_bar(
            total=len(tasks), desc="episodes", disable=(not progress) if progress is not None else None
        )

        def record(jf, p, i, res):
            jf.write(json.dumps(res) + "\n")
            jf.flush()
            bar.update(1)
            log(
                f"  {p:>20s} ep {i:2d}: {'ok ' if res['success'] else 'FAIL'} "
                f"scoops {res['n_scoops']:4d} residual {100 * res['terminal_residual']:5.2f}% "
                f"load {res['mean_load_m3']:.2f} m3 ({res['wall_s']:.0f} s)"
            )

        def over():
            return time_budget_s is not None and time.perf_counter() - t0 > time_budget_s

        with open(journal, "a") as jf:
            if workers == 1:  # in this process: no spawn cost (tests, small runs)
                _init_worker(settings, 0)
                for p, i in tasks:
                    if over():
                        break
                    record(jf, p, i, _run_task(p, i))
            else:
                import multiprocessing as mp

                with ProcessPoolExecutor(
                    max_workers=workers,
                    mp_context=mp.get_context("spawn"),
                    initializer=_init_worker,
                    initargs=(settings, 1),
                ) as pool:
                    pending = {}
                    queue = list(tasks)
                    while queue or pending:
                        while queue and len(pending) < 2 * workers and not over():
                            p, i = queue.pop(0)
                            pending[pool.submit(_run_task, p, i)] = (p, i)
                        if not pending:
                            break
                        finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                        for fut in finished:
                            p, i = pending.pop(fut)
                            record(jf, p, i, fut.result())
        bar.close()
    results = [r for r in load_results(journal) if r.policy in policies and r.episode < settings.episodes]
    complete = all(
        (p, i) in {(r.policy, r.episode) for r in results} for p in policies for i in range(settings.episodes)
    )
    meta = {"settings": settings.__dict__, "complete": complete, "wall_s": time.perf_counter() - t0}
    summary = write_outputs(results, out, policies=policies, meta=meta)
    summary["complete"] = complete
    return summary
