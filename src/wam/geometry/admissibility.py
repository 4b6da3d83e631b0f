"""The geometric admissibility rules, once, for every policy and simulator (paper: "Geometric Candidate
Construction and Admissibility").

An action ``a`` is admissible in state ``s_t`` (``a`` in ``A_legal(s_t)``) when

1. ``finite_in_range``: its seven normalized components are finite and lie in ``[-1, 1]``;
2. ``in_workspace``: its entry, cutting-start and cutting-end points ``e``, ``b``, ``c`` lie inside the
   workspace ``Omega = [0, 60]^2`` m;
3. ``corridor``: its approach-corridor height ``h_cor`` (the highest terrain sampled 6-11 m behind
   ``e`` over +-1.65 m about the heading, :mod:`wam.geometry.scoop_path`) is at most 0.25 m;
4. ``swept_volume``: its capacity-limited swept volume ``min(G, C)`` is at least 0.05 m^3;
5. ``entry_displacement``: its entry point lies within 9 m of the previous one, except on the first
   scoop or after two consecutive scoops that loaded less than 0.25 m^3 (the machine may relocate).

A candidate *set* additionally needs distinct members: ``min_u |a - u|_2 >= delta_a = 0.02`` in
normalized action space (:func:`is_distinct`, :func:`select_distinct`).

The rules are pure numpy over per-candidate plan quantities (:class:`PlanQuantities`, arrays over N
candidates), so a caller plans a whole batch once and filters it in one pass. Every rule reports its
own verdict (:class:`AdmissibilityReport`), so a log can say which rule rejected a candidate.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from wam.geometry.action import ACTION_DIM

__all__ = [
    "DEFAULT_CONFIG",
    "RULES",
    "AdmissibilityConfig",
    "AdmissibilityReport",
    "DecisionState",
    "PlanQuantities",
    "check",
    "corridor_clear",
    "enough_swept_volume",
    "entry_displacement_m",
    "entry_within_reach",
    "finite_in_range",
    "inside_workspace",
    "is_distinct",
    "relocation_allowed",
    "select_distinct",
]

RULES: tuple[str, ...] = ("finite_in_range", "in_workspace", "corridor", "swept_volume", "entry_displacement")


@dataclass(frozen=True)
class AdmissibilityConfig:
    """Thresholds of the filter (the paper's values; SI units).

    Attributes:
        workspace_min_m: Lower corner of Omega (x and y) [m].
        workspace_max_m: Upper corner of Omega (x and y) [m].
        max_corridor_height_m: Largest allowed approach-corridor height h_cor [m].
        min_swept_volume_m3: Smallest allowed capacity-limited swept volume min(G, C) [m^3].
        max_entry_displacement_m: Largest allowed distance between consecutive entry points [m].
        low_volume_m3: A scoop loading less than this counts towards the relocation streak [m^3].
        relocation_streak: Consecutive low-volume scoops that lift the displacement rule.
        distinct_delta: Distinctness threshold delta_a in normalized action space [-].
        capacity_m3: Bucket capacity C [m^3] (the paper's MinSlope bucket: 6 m^3).
    """

    workspace_min_m: float = 0.0
    workspace_max_m: float = 60.0
    max_corridor_height_m: float = 0.25
    min_swept_volume_m3: float = 0.05
    max_entry_displacement_m: float = 9.0
    low_volume_m3: float = 0.25
    relocation_streak: int = 2
    distinct_delta: float = 0.02
    capacity_m3: float = 6.0

    def with_capacity(self, capacity_m3: float | None) -> AdmissibilityConfig:
        """These thresholds for a bucket of capacity ``capacity_m3`` [m^3] (unchanged when None or equal)."""
        if capacity_m3 is None or float(capacity_m3) == self.capacity_m3:
            return self
        return _with_capacity(self, float(capacity_m3))


@functools.lru_cache(maxsize=64)
def _with_capacity(config: AdmissibilityConfig, capacity_m3: float) -> AdmissibilityConfig:
    # Cached: environments ask once per decision with the same (config, C), and replace() is slow.
    return replace(config, capacity_m3=capacity_m3)


DEFAULT_CONFIG = AdmissibilityConfig()


@dataclass(frozen=True)
class DecisionState:
    """What the displacement rule needs to know about the episode so far.

    Attributes:
        scoop_index: Index t of the scoop being decided (0 for the first scoop).
        prev_entry_xy: World x, y of the previous scoop's entry point [m], None before the first scoop.
        low_volume_streak: Consecutive previous scoops that loaded less than ``low_volume_m3``.
    """

    scoop_index: int = 0
    prev_entry_xy: tuple[float, float] | None = None
    low_volume_streak: int = 0

    @classmethod
    def from_env(cls, env) -> DecisionState:
        """Read ``scoop_index``, ``prev_entry_xy`` and ``low_volume_streak`` off an environment (for
        example :class:`wam.datagen.minslope.MinSlopeEnv`); missing ones take the first-scoop values."""
        prev = getattr(env, "prev_entry_xy", None)
        if prev is not None:
            prev = (float(prev[0]), float(prev[1]))
        return cls(int(getattr(env, "scoop_index", 0)), prev, int(getattr(env, "low_volume_streak", 0)))

    @property
    def first_scoop(self) -> bool:
        return self.scoop_index == 0 or self.prev_entry_xy is None


@dataclass(frozen=True)
class PlanQuantities:
    """Per-candidate quantities of the planned scoops, arrays over N candidates.

    Attributes:
        e_xy, b_xy, c_xy: Entry, cutting-start and cutting-end points, world frame [m], ``(N, 2)``.
        corridor_height_m: Approach-corridor height h_cor [m], ``(N,)``.
        swept_volume_m3: Swept volume G(H_t, a) before the capacity limit [m^3], ``(N,)``.
    """

    e_xy: np.ndarray
    b_xy: np.ndarray
    c_xy: np.ndarray
    corridor_height_m: np.ndarray
    swept_volume_m3: np.ndarray

    def __post_init__(self):
        n = len(self.corridor_height_m)
        for name in ("e_xy", "b_xy", "c_xy"):
            arr = getattr(self, name)
            if arr.shape != (n, 2):
                raise ValueError(f"{name} must have shape ({n}, 2), got {arr.shape}")
        if self.swept_volume_m3.shape != (n,):
            raise ValueError(f"swept_volume_m3 must have shape ({n},), got {self.swept_volume_m3.shape}")

    def __len__(self) -> int:
        return len(self.corridor_height_m)

    @classmethod
    def from_plans(cls, plans: Sequence) -> PlanQuantities:
        """Stack the fields of plan objects (``e_xy``, ``b_xy``, ``c_xy``, ``corridor_height_m``,
        ``swept_volume_m3``; for example ``MinSlopeEnv.plan_batch``'s ``ScoopPlan``)."""
        if len(plans) == 0:
            empty = np.zeros((0, 2))
            return cls(empty, empty, empty, np.zeros(0), np.zeros(0))
        # One concatenation for the points and one array for the scalars: this runs once per decision
        # in the behaviour policy, and building N small arrays per field costs several times more.
        n = len(plans)
        pts = np.concatenate([xy for p in plans for xy in (p.e_xy, p.b_xy, p.c_xy)]).astype(np.float64)
        if pts.shape != (6 * n,):
            raise ValueError(f"e_xy, b_xy, c_xy must be (x, y) pairs ({pts.size} values for {n} plans)")
        pts = pts.reshape(n, 3, 2)
        scalars = np.array([(p.corridor_height_m, p.swept_volume_m3) for p in plans], dtype=np.float64)
        return cls(pts[:, 0], pts[:, 1], pts[:, 2], scalars[:, 0], scalars[:, 1])

    def capacity_limited_volume(self, capacity_m3: float) -> np.ndarray:
        """``min(G, C)`` [m^3]; a NaN G stays NaN (and fails the volume rule)."""
        return np.minimum(self.swept_volume_m3, capacity_m3)


@dataclass
class AdmissibilityReport:
    """The verdict of every rule for every candidate.

    Attributes:
        rules: Rule name -> boolean ``(N,)`` array, True where the candidate passes the rule.
        admissible: True where every rule passes, ``(N,)``.
        entry_displacement_m: Distance of each entry point from the previous one [m] (0 on the first scoop).
    """

    rules: dict[str, np.ndarray]
    admissible: np.ndarray
    entry_displacement_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def violations(self, i: int) -> list[str]:
        """Names of every rule candidate ``i`` violates, in :data:`RULES` order (empty if admissible)."""
        return [name for name in RULES if not self.rules[name][i]]

    def first_violation(self, i: int) -> str | None:
        """Name of the first rule candidate ``i`` violates, None if it is admissible."""
        failed = self.violations(i)
        return failed[0] if failed else None

    def rejections(self) -> dict[str, int]:
        """How many candidates each rule rejects (a candidate may count under several rules)."""
        return {name: int(np.count_nonzero(~self.rules[name])) for name in RULES}


# ---- the rules, each vectorised over N candidates ----------------------------------------------
def finite_in_range(actions: np.ndarray) -> np.ndarray:
    """Rule 1: every normalized component finite and in ``[-1, 1]``; ``(N, 7)`` -> ``(N,)``."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, ACTION_DIM)
    # max propagates NaN and NaN compares False, so |a| <= 1 alone already rejects NaN and +-inf.
    return np.abs(a).max(axis=1) <= 1.0


def inside_workspace(points_xy: np.ndarray, *, config: AdmissibilityConfig = DEFAULT_CONFIG) -> np.ndarray:
    """Rule 2: all points of each candidate inside Omega (closed square); ``(N, K, 2)`` or ``(N, 2)``
    [m] -> ``(N,)``. A NaN point (no plan) is outside."""
    pts = np.asarray(points_xy, dtype=np.float64)
    flat = pts.reshape(len(pts), -1)
    # min/max propagate NaN, and a NaN compares False: a NaN point fails.
    return (flat.min(axis=1) >= config.workspace_min_m) & (flat.max(axis=1) <= config.workspace_max_m)


def corridor_clear(
    corridor_height_m: np.ndarray, *, config: AdmissibilityConfig = DEFAULT_CONFIG
) -> np.ndarray:
    """Rule 3: approach-corridor height ``h_cor <= max_corridor_height_m`` [m]; NaN fails."""
    return np.asarray(corridor_height_m, dtype=np.float64) <= config.max_corridor_height_m


def enough_swept_volume(
    swept_volume_m3: np.ndarray, *, config: AdmissibilityConfig = DEFAULT_CONFIG
) -> np.ndarray:
    """Rule 4: capacity-limited swept volume ``min(G, C) >= min_swept_volume_m3`` [m^3]; NaN fails."""
    g = np.minimum(np.asarray(swept_volume_m3, dtype=np.float64), config.capacity_m3)
    return g >= config.min_swept_volume_m3


def entry_displacement_m(e_xy: np.ndarray, state: DecisionState) -> np.ndarray:
    """Distance d_e of each entry point from the previous entry point [m]; 0 on the first scoop."""
    e_xy = np.asarray(e_xy, dtype=np.float64).reshape(-1, 2)
    if state.first_scoop:
        return np.zeros(len(e_xy))
    return np.hypot(e_xy[:, 0] - state.prev_entry_xy[0], e_xy[:, 1] - state.prev_entry_xy[1])


def relocation_allowed(state: DecisionState, *, config: AdmissibilityConfig = DEFAULT_CONFIG) -> bool:
    """True when the displacement rule is lifted: the first scoop, or after ``relocation_streak``
    consecutive scoops loading less than ``low_volume_m3``."""
    return state.first_scoop or state.low_volume_streak >= config.relocation_streak


def entry_within_reach(
    displacement_m: np.ndarray, state: DecisionState, *, config: AdmissibilityConfig = DEFAULT_CONFIG
) -> np.ndarray:
    """Rule 5: entry displacement ``d_e <= max_entry_displacement_m`` [m] unless relocation is allowed."""
    d_e = np.asarray(displacement_m, dtype=np.float64).reshape(-1)
    if relocation_allowed(state, config=config):
        return np.ones(len(d_e), dtype=bool)
    return d_e <= config.max_entry_displacement_m


def check(
    actions: np.ndarray,
    quantities: PlanQuantities,
    state: DecisionState,
    *,
    config: AdmissibilityConfig = DEFAULT_CONFIG,
) -> AdmissibilityReport:
    """Apply the five admissibility rules to ``N`` candidate actions ``(N, 7)`` and their plan quantities."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, ACTION_DIM)
    if len(a) != len(quantities):
        raise ValueError(f"{len(a)} actions but {len(quantities)} plan quantities")
    d_e = entry_displacement_m(quantities.e_xy, state)
    # Comparisons with NaN are False without a warning, so a NaN quantity simply fails its rule.
    rules = {
        "finite_in_range": finite_in_range(a),
        "in_workspace": inside_workspace(
            np.concatenate([quantities.e_xy, quantities.b_xy, quantities.c_xy], axis=1), config=config
        ),
        "corridor": corridor_clear(quantities.corridor_height_m, config=config),
        "swept_volume": enough_swept_volume(quantities.swept_volume_m3, config=config),
        "entry_displacement": entry_within_reach(d_e, state, config=config),
    }
    admissible = rules[RULES[0]].copy()
    for name in RULES[1:]:
        admissible &= rules[name]
    return AdmissibilityReport(rules, admissible, d_e)


# ---- distinctness of a candidate set ------------------------------------------------------------
def is_distinct(a: np.ndarray, accepted: np.ndarray, *, delta: float = DEFAULT_CONFIG.distinct_delta) -> bool:
    """True when ``min_u |a - u|_2 >= delta`` over the accepted set (vacuously true for an empty set)."""
    accepted = np.asarray(accepted, dtype=np.float64).reshape(-1, ACTION_DIM)
    if len(accepted) == 0:
        return True
    return bool(np.min(np.linalg.norm(accepted - np.asarray(a, dtype=np.float64), axis=1)) >= delta)


def select_distinct(
    actions: np.ndarray,
    admissible: np.ndarray,
    *,
    accepted: np.ndarray | None = None,
    limit: int = 5,
    delta: float = DEFAULT_CONFIG.distinct_delta,
) -> list[int]:
    """Examine ``actions`` in order; return the indices of those that are admissible and distinct from
    ``accepted`` and from each other, stopping once ``accepted`` plus the new ones reach ``limit``."""
    actions = np.asarray(actions, dtype=np.float64).reshape(-1, ACTION_DIM)
    kept = [] if accepted is None else [np.asarray(u, dtype=np.float64) for u in accepted]
    chosen: list[int] = []
    for i in np.flatnonzero(admissible):
        if len(kept) >= limit:
            break
        if is_distinct(actions[i], np.asarray(kept).reshape(-1, ACTION_DIM), delta=delta):
            kept.append(actions[i])
            chosen.append(int(i))
    return chosen
