"""Diffusion-5: the ordered candidate set of one decision from the proposal DDPM (paper: "Diffusion
Action Proposal").

Each round draws 16 proposals in one batch through the full 50-step reverse process, seeded by
``xi_e + 9176 t + 7919 r``; the proposals are planned in one ``plan_batch`` call, examined in generation
order and accepted when admissible and at least ``delta_a = 0.02`` from every accepted one. Sampling
stops at five accepted proposals or after eight rounds (at most 128 examined); with fewer than five the
incomplete set is discarded and the complete Geometric-5 set takes its place.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from wam.geometry.action import ACTION_DIM
from wam.plan.admissibility import (
    AdmissibilityConfig,
    DecisionState,
    check_plans,
    config_for_env,
    select_distinct,
)
from wam.plan.diffusion import ProposalModel
from wam.plan.geometric import TARGET_FILL, build_geometric5
from wam.plan.protocol import PlanningEnv
from wam.plan.seeding import proposal_generator

__all__ = ["CandidateSet", "DiffusionProposer"]


@dataclass
class CandidateSet:
    """The ordered candidates of one decision.

    Attributes:
        actions: Candidates ``(K, 7)`` in acceptance (generation) order, or role order for Geometric-5.
        plans: The environment's plan (:class:`~wam.plan.protocol.PlannedScoop`) of each candidate.
        source: ``"diffusion"``, ``"geometric"`` or ``"geometric-fallback"`` (Diffusion-5 fell short).
        rounds: Diffusion rounds drawn (0 for a purely geometric set).
        examined: Diffusion proposals examined.
        j_geom: ``J_geom`` of each candidate where known (Geometric-5), else None.
        roles: Geometric role names, else None.
        timing: Seconds spent per stage (``proposal``, ``admissibility``).
    """

    actions: np.ndarray
    plans: list
    source: str
    rounds: int = 0
    examined: int = 0
    j_geom: np.ndarray | None = None
    roles: list[str] | None = None
    timing: dict[str, float] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.actions)


def geometric_candidates(
    env: PlanningEnv,
    *,
    episode_seed: int,
    state: DecisionState,
    config: AdmissibilityConfig,
    target_fill: float,
    previous_action: np.ndarray | None,
    source: str = "geometric",
    timing: dict[str, float] | None = None,
) -> CandidateSet:
    """The Geometric-5 set as a :class:`CandidateSet` (proposal time = construction minus planning)."""
    timing = {} if timing is None else timing
    inner: dict[str, float] = {}
    t0 = time.perf_counter()
    g = build_geometric5(
        env,
        episode_seed=episode_seed,
        state=state,
        config=config,
        target_fill=target_fill,
        previous_action=previous_action,
        timing=inner,
    )
    total = time.perf_counter() - t0
    timing["admissibility"] = timing.get("admissibility", 0.0) + inner.get("admissibility", 0.0)
    timing["proposal"] = timing.get("proposal", 0.0) + total - inner.get("admissibility", 0.0)
    return CandidateSet(g.actions, g.plans, source, j_geom=g.j_geom, roles=g.roles, timing=timing)


class DiffusionProposer:
    """Diffusion-5 with the Geometric-5 fallback.

    Args:
        model: The trained :class:`~wam.plan.diffusion.ProposalModel`.
        per_round: Proposals drawn per round (16).
        max_rounds: Rounds before falling back (8).
        n_candidates: Accepted proposals that complete the set (5).
        target_fill: g*, the desired fill fraction conditioning the proposals (0.85).
        config: The admissibility thresholds (shared with every policy).
    """

    def __init__(
        self,
        model: ProposalModel,
        *,
        per_round: int = 16,
        max_rounds: int = 8,
        n_candidates: int = 5,
        target_fill: float = TARGET_FILL,
        config: AdmissibilityConfig | None = None,
    ):
        self.model = model
        self.per_round = per_round
        self.max_rounds = max_rounds
        self.n_candidates = n_candidates
        self.target_fill = target_fill
        self.config = config or AdmissibilityConfig()

    def propose(
        self,
        env: PlanningEnv,
        *,
        episode_seed: int,
        state: DecisionState | None = None,
        previous_action: np.ndarray | None = None,
    ) -> CandidateSet:
        """The candidate set of the environment's current decision (no side effects on ``env``)."""
        state = state or DecisionState.from_env(env)
        config = config_for_env(env, self.config)
        timing = {"proposal": 0.0, "admissibility": 0.0}
        t0 = time.perf_counter()
        cond = self.model.condition(env.heights, float(env.remaining_ratio), self.target_fill)
        timing["proposal"] += time.perf_counter() - t0
        accepted: list[np.ndarray] = []
        plans: list = []
        examined = 0
        rounds = 0
        for r in range(self.max_rounds):
            rounds = r + 1
            t0 = time.perf_counter()
            props = self.model.sample(
                cond, self.per_round, generator=proposal_generator(episode_seed, state.scoop_index, r)
            )
            t1 = time.perf_counter()
            round_plans = list(env.plan_batch(props))
            report = check_plans(props, round_plans, state, config=config)
            prior = np.asarray(accepted).reshape(-1, ACTION_DIM)
            new = select_distinct(
                props, report.admissible, accepted=prior, limit=self.n_candidates, delta=config.distinct_delta
            )
            t2 = time.perf_counter()
            timing["proposal"] += t1 - t0
            timing["admissibility"] += t2 - t1
            # Proposals after the fifth accepted one are never examined.
            examined += self.per_round if len(accepted) + len(new) < self.n_candidates else new[-1] + 1
            accepted.extend(props[i] for i in new)
            plans.extend(round_plans[i] for i in new)
            if len(accepted) >= self.n_candidates:
                return CandidateSet(np.asarray(accepted), plans, "diffusion", rounds, examined, timing=timing)
        fallback = geometric_candidates(
            env,
            episode_seed=episode_seed,
            state=state,
            config=config,
            target_fill=self.target_fill,
            previous_action=previous_action,
            source="geometric-fallback",
            timing=timing,
        )
        fallback.rounds, fallback.examined = rounds, examined
        return fallback
