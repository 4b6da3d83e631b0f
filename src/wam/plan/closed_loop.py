"""Closed-loop depletion: one policy digs one pile until <= 10% residual volume or 1600 scoops.

An episode succeeds when the residual pile volume is at most ``residual_threshold`` of the initial
volume; its ``N10`` is the number of executed scoops that took. An episode that does not get there
within ``max_scoops`` is a failure, right-censored at that count (no N10).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from wam.plan.policies import STAGES
from wam.plan.protocol import PlanningEnv

__all__ = ["EpisodeResult", "run_episode", "timing_summary"]


@dataclass
class EpisodeResult:
    """The outcome of one closed-loop episode.

    Attributes:
        policy: Policy name.
        episode: Index of the test configuration.
        seed: Episode seed xi_e.
        success: Residual reached the threshold.
        n_scoops: Scoops executed.
        n10: Scoops to the threshold (success only), else None (right-censored at ``n_scoops``).
        terminal_residual: Remaining / initial pile volume at the end [-].
        mean_load_m3: Mean loaded volume per executed scoop [m^3].
        volumes_m3: Loaded volume of every scoop [m^3].
        remaining: Remaining-volume ratio after every scoop [-].
        sources: Counts of candidate-set sources (diffusion, geometric-fallback, ...).
        timing_ms: Per-stage decision time [ms]: mean and median over the decisions.
        wall_s: Wall-clock seconds of the episode.
    """

    policy: str
    episode: int
    seed: int
    success: bool
    n_scoops: int
    n10: int | None
    terminal_residual: float
    mean_load_m3: float
    volumes_m3: list[float] = field(default_factory=list)
    remaining: list[float] = field(default_factory=list)
    sources: dict[str, int] = field(default_factory=dict)
    timing_ms: dict[str, dict[str, float]] = field(default_factory=dict)
    wall_s: float = 0.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeResult:
        return cls(**d)


def timing_summary(per_decision: dict[str, list[float]]) -> dict[str, dict[str, float]]:
    """Mean and median [ms] of each stage and of the total, from per-decision seconds."""
    out = {}
    total = None
    for stage in STAGES:
        v = np.asarray(per_decision.get(stage, []), dtype=np.float64) * 1e3
        if v.size == 0:
            continue
        total = v if total is None else total + v
        out[stage] = {"mean": float(v.mean()), "median": float(np.median(v))}
    if total is not None:
        out["total"] = {"mean": float(total.mean()), "median": float(np.median(total))}
    return out


def run_episode(
    env: PlanningEnv,
    policy,
    *,
    episode_seed: int,
    episode: int = 0,
    max_scoops: int | None = None,
    progress: bool | None = False,
    reset: bool = True,
) -> EpisodeResult:
    """Run ``policy`` on ``env`` until the environment reports done (threshold or its own scoop limit)
    or ``max_scoops`` scoops, whichever comes first.

    Args:
        env: A :class:`~wam.plan.protocol.PlanningEnv` (for example a ``MinSlopeEnv``).
        policy: A policy of :mod:`wam.plan.policies` (``decide(env, *, episode_seed, previous_action)``).
        episode_seed: xi_e, handed to the policy (the proposal seed schedule).
        episode: Index recorded in the result.
        max_scoops: Extra limit below the environment's own ``max_scoops``.
        progress: A tqdm bar over scoops (None: only on a terminal).
        reset: Call ``env.reset()`` first.
    """
    from wam.progress import progress_bar

    if reset:
        env.reset()
    limit = int(env.max_scoops)
    if max_scoops is not None:
        limit = min(limit, int(max_scoops))
    per_stage: dict[str, list[float]] = {s: [] for s in STAGES}
    volumes: list[float] = []
    remaining: list[float] = []
    sources: dict[str, int] = {}
    previous = None
    t_start = time.perf_counter()
    bar = progress_bar(
        total=limit,
        desc=f"{getattr(policy, 'name', 'policy')} ep {episode}",
        leave=False,
        disable=(not progress) if progress is not None else None,
    )
    try:
        while not env.done and len(volumes) < limit:
            d = policy.decide(env, episode_seed=episode_seed, previous_action=previous)
            for s in STAGES:
                per_stage[s].append(d.timing.get(s, 0.0))
            sources[d.source] = sources.get(d.source, 0) + 1
            res = env.step(d.action)
            previous = d.action
            volumes.append(float(res.volume_m3))
            remaining.append(float(res.remaining_ratio))
            bar.update(1)
            if len(volumes) % 20 == 0:
                bar.set_postfix(rho=f"{res.remaining_ratio:.3f}", load=f"{np.mean(volumes[-20:]):.2f}")
    finally:
        bar.close()
    success = bool(env.success)
    return EpisodeResult(
        policy=getattr(policy, "name", type(policy).__name__),
        episode=int(episode),
        seed=int(episode_seed),
        success=success,
        n_scoops=len(volumes),
        n10=len(volumes) if success else None,
        terminal_residual=float(env.remaining_ratio),
        mean_load_m3=float(np.mean(volumes)) if volumes else 0.0,
        volumes_m3=volumes,
        remaining=remaining,
        sources=sources,
        timing_ms=timing_summary(per_stage),
        wall_s=time.perf_counter() - t_start,
    )
