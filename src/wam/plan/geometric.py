"""Geometric-5: five deterministic fixed-role candidates around a volume-seeking anchor (paper:
"Geometric Candidate Construction and Admissibility").

1. **Anchor.** A deterministic grid of actions over lateral offset, heading and a joint
   cutting-length/depth scale (plus the previous executed action, when there is one) is planned on the
   current terrain; the admissible member with the smallest ``J_geom`` (whose leading term is
   ``|min(G, C) - V*|``, so its swept volume approaches ``V* = g* C``) is the anchor.
2. **Role targets.** The anchor; shorter/shallower and longer/deeper cuts (``l`` and ``d_max`` jointly
   offset by -0.16 / +0.16); left/right work-face shifts (``psi`` and ``y`` jointly offset by
   +(0.035, 0.080) / -(0.035, 0.080)); all clipped to ``[-1, 1]``.
3. **Pool.** 128 anchor-centred proposals (the five role targets first, then Gaussian perturbations of
   the anchor on the seed schedule, so the set is deterministic per episode seed and scoop) are
   filtered by :mod:`wam.plan.admissibility`.
4. **Assignment.** Each role in turn takes the unused admissible, distinct candidate minimising
   ``J_role(a, r_k) = sum_j ((a_j - r_kj) / sigma_j)^2 + 0.02 J_geom(a)`` with
   ``sigma = (0.05, 0.10, 0.10, 0.18, 0.18, 0.10, 1.0)``, where
   ``J_geom = |min(G, C) - V*| + 18 [h_cor - 0.05]+ + 0.05 d_e + 1.5 [d_e - 7.5]+`` (m, m^3).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from wam.geometry.action import ACTION_DIM
from wam.plan.admissibility import (
    AdmissibilityConfig,
    AdmissibilityReport,
    DecisionState,
    PlanQuantities,
    check,
    entry_displacement_m,
    is_distinct,
)
from wam.plan.protocol import PlanningEnv
from wam.plan.seeding import rng_for

__all__ = [
    "CUT_OFFSET",
    "LATERAL_OFFSET",
    "POOL_SIZE",
    "ROLE_NAMES",
    "ROLE_SIGMA",
    "TARGET_FILL",
    "GeometricSet",
    "anchor_grid",
    "assign_roles",
    "build_geometric5",
    "j_geom",
    "j_role",
    "role_targets",
]

TARGET_FILL = 0.85  # g*: the desired bucket-fill fraction at evaluation
ROLE_NAMES: tuple[str, ...] = ("anchor", "shorter_shallower", "longer_deeper", "left", "right")
ROLE_SIGMA = np.array([0.05, 0.10, 0.10, 0.18, 0.18, 0.10, 1.0])
CUT_OFFSET = 0.16  # joint offset of cutting length and depth (normalized)
LATERAL_OFFSET = (0.035, 0.080)  # joint offset of heading and lateral offset (normalized)
POOL_SIZE = 128
# Spread of the anchor-centred pool: the role sigmas, except the curl whose sigma (1.0) only says
# that J_role does not care about it; a narrower spread keeps the pool's curl near the anchor's.
POOL_SPREAD = np.array([0.05, 0.10, 0.10, 0.18, 0.18, 0.10, 0.25])
# Indices of the action coordinates (wam.geometry.action.ACTION_NAMES order).
_PSI, _Y, _APP, _L, _D, _V, _K = range(ACTION_DIM)


def anchor_grid(*, previous_action: np.ndarray | None = None) -> np.ndarray:
    """The deterministic anchor-search grid ``(M, 7)``: 5 lateral offsets x 3 headings x 8 joint cut
    scales (cutting length and depth raised together from the smallest to the largest cut), neutral
    approach, speed and curl; the previous executed action is appended when given."""
    rows = []
    for y in (-0.8, -0.4, 0.0, 0.4, 0.8):
        for psi in (-0.4, 0.0, 0.4):
            for s in np.linspace(-1.0, 1.0, 8):
                a = np.zeros(ACTION_DIM)
                a[_PSI], a[_Y], a[_L], a[_D] = psi, y, s, s
                rows.append(a)
    grid = np.asarray(rows)
    if previous_action is not None:
        grid = np.vstack([grid, np.clip(np.asarray(previous_action, dtype=np.float64).reshape(1, -1), -1, 1)])
    return grid


def role_targets(anchor: np.ndarray) -> np.ndarray:
    """The five role targets ``(5, 7)`` in :data:`ROLE_NAMES` order, clipped to ``[-1, 1]``."""
    anchor = np.asarray(anchor, dtype=np.float64).reshape(ACTION_DIM)
    targets = np.repeat(anchor[None], 5, axis=0)
    targets[1, [_L, _D]] -= CUT_OFFSET
    targets[2, [_L, _D]] += CUT_OFFSET
    targets[3, [_PSI, _Y]] += LATERAL_OFFSET
    targets[4, [_PSI, _Y]] -= LATERAL_OFFSET
    return np.clip(targets, -1.0, 1.0)


def j_geom(
    quantities: PlanQuantities,
    state: DecisionState,
    *,
    target_volume_m3: float,
    capacity_m3: float,
) -> np.ndarray:
    """The handcrafted geometric score ``(N,)``; smaller is better. NaN volumes score +inf."""
    g = quantities.capacity_limited_volume(capacity_m3)
    d_e = entry_displacement_m(quantities.e_xy, state)
    score = (
        np.abs(g - target_volume_m3)
        + 18.0 * np.maximum(quantities.corridor_height_m - 0.05, 0.0)
        + 0.05 * d_e
        + 1.5 * np.maximum(d_e - 7.5, 0.0)
    )
    return np.where(np.isfinite(score), score, np.inf)


def j_role(actions: np.ndarray, target: np.ndarray, j_geom_values: np.ndarray) -> np.ndarray:
    """``J_role(a, r) = sum_j ((a_j - r_j) / sigma_j)^2 + 0.02 J_geom(a)`` for ``(N, 7)`` actions."""
    diff = (np.asarray(actions) - np.asarray(target)[None]) / ROLE_SIGMA[None]
    return np.sum(diff * diff, axis=1) + 0.02 * np.asarray(j_geom_values)


def assign_roles(
    actions: np.ndarray,
    admissible: np.ndarray,
    j_geom_values: np.ndarray,
    targets: np.ndarray,
    *,
    delta: float = 0.02,
) -> list[int | None]:
    """For each role target in order, the index of the unused admissible candidate, distinct from those
    already taken, with the smallest ``J_role``; None where no candidate is left."""
    actions = np.asarray(actions, dtype=np.float64)
    free = np.asarray(admissible, dtype=bool).copy()
    taken: list[int] = []
    out: list[int | None] = []
    for target in targets:
        cost = np.where(free, j_role(actions, target, j_geom_values), np.inf)
        choice = None
        for i in np.argsort(cost, kind="stable"):
            if not np.isfinite(cost[i]):
                break
            if is_distinct(actions[i], actions[taken], delta=delta):
                choice = int(i)
                break
        out.append(choice)
        if choice is not None:
            taken.append(choice)
            free[choice] = False
    return out


@dataclass
class GeometricSet:
    """The Geometric-5 candidate set of one decision.

    Attributes:
        actions: Candidates ``(K, 7)`` in role order (K = 5 unless the pool ran dry).
        roles: Role name of each candidate.
        plans: The environment's ``ScoopPlan`` of each candidate.
        j_geom: ``J_geom`` of each candidate.
        admissible: Whether each candidate is admissible (False only in the no-admissible-action fallback).
        anchor: The anchor action ``(7,)``.
        planned: Number of actions planned to build the set (anchor grid and pools).
    """

    actions: np.ndarray
    roles: list[str]
    plans: list
    j_geom: np.ndarray
    admissible: np.ndarray
    anchor: np.ndarray
    planned: int = 0
    report: AdmissibilityReport | None = field(default=None, repr=False)

    def __len__(self) -> int:
        return len(self.actions)


def _plan_and_check(planner, actions, state, config, timing):
    t0 = time.perf_counter()
    plans = list(planner.plan_batch(np.asarray(actions, dtype=np.float64)))
    q = PlanQuantities.from_plans(plans)
    report = check(actions, q, state, config=config)
    if timing is not None:
        timing["admissibility"] = timing.get("admissibility", 0.0) + time.perf_counter() - t0
    return plans, q, report


def build_geometric5(
    planner: PlanningEnv,
    *,
    episode_seed: int,
    state: DecisionState | None = None,
    config: AdmissibilityConfig | None = None,
    target_fill: float = TARGET_FILL,
    previous_action: np.ndarray | None = None,
    pool_size: int = POOL_SIZE,
    max_pool_rounds: int = 3,
    timing: dict[str, float] | None = None,
) -> GeometricSet:
    """Build the Geometric-5 set on the planner's current terrain.

    Args:
        planner: The environment (:class:`~wam.plan.protocol.PlanningEnv`, for example a ``MinSlopeEnv``);
            when ``state`` is None its ``scoop_index``/``prev_entry_xy``/``low_volume_streak`` are read.
        episode_seed: Episode seed xi_e; the pool's perturbations follow the seed schedule.
        state: The decision state (defaults to the planner's).
        config: Admissibility thresholds and the capacity C.
        target_fill: g*, so that V* = g* C.
        previous_action: The last executed action, added to the anchor grid (keeps the anchor near the
            working face between scoops).
        pool_size: Size of each anchor-centred pool (128 in the paper).
        max_pool_rounds: If a pool leaves a role empty, another pool with twice the spread is drawn,
            at most this many pools in all.
        timing: When given, ``timing["admissibility"]`` accumulates the seconds spent planning and
            checking candidates (the rest of the construction is proposal time).
    """
    config = config or AdmissibilityConfig()
    if state is None:
        state = DecisionState.from_env(planner)
    v_star = target_fill * config.capacity_m3

    grid = anchor_grid(previous_action=previous_action)
    grid_plans, grid_q, grid_rep = _plan_and_check(planner, grid, state, config, timing)
    grid_j = j_geom(grid_q, state, target_volume_m3=v_star, capacity_m3=config.capacity_m3)
    planned = len(grid)
    if grid_rep.admissible.any():
        anchor = grid[int(np.argmin(np.where(grid_rep.admissible, grid_j, np.inf)))]
    else:
        anchor = grid[int(np.argmin(grid_j))]
    targets = role_targets(anchor)

    all_a, all_plans = [], []
    all_ok, all_j = np.zeros(0, dtype=bool), np.zeros(0)
    report = None
    for pool_round in range(max_pool_rounds):
        rng = rng_for(episode_seed, state.scoop_index, pool_round)
        n_noise = pool_size - (len(targets) if pool_round == 0 else 0)
        noise = rng.standard_normal((n_noise, ACTION_DIM)) * POOL_SPREAD * (2.0**pool_round)
        pool = np.clip(anchor[None] + noise, -1.0, 1.0)
        if pool_round == 0:
            pool = np.vstack([targets, pool])
        plans, q, report = _plan_and_check(planner, pool, state, config, timing)
        planned += len(pool)
        all_a.append(pool)
        all_plans.extend(plans)
        all_ok = np.concatenate([all_ok, report.admissible])
        pool_j = j_geom(q, state, target_volume_m3=v_star, capacity_m3=config.capacity_m3)
        all_j = np.concatenate([all_j, pool_j])
        chosen = assign_roles(np.vstack(all_a), all_ok, all_j, targets, delta=config.distinct_delta)
        if all(c is not None for c in chosen):
            break
    actions_all = np.vstack(all_a)
    picks = [(ROLE_NAMES[k], c) for k, c in enumerate(chosen) if c is not None]
    if not picks:
        # Nothing admissible anywhere: fall back to the best-scoring planned action so the episode can
        # go on (its low volume then builds the streak that allows the machine to relocate).
        cand_a = np.vstack([grid, actions_all])
        cand_j = np.concatenate([grid_j, all_j])
        best = int(np.argmin(cand_j))
        plans = grid_plans + all_plans
        return GeometricSet(
            cand_a[best : best + 1],
            ["fallback"],
            [plans[best]],
            cand_j[best : best + 1],
            np.zeros(1, dtype=bool),
            anchor,
            planned,
            report,
        )
    idx = [c for _, c in picks]
    return GeometricSet(
        actions_all[idx],
        [r for r, _ in picks],
        [all_plans[i] for i in idx],
        all_j[idx],
        np.ones(len(idx), dtype=bool),
        anchor,
        planned,
        report,
    )
