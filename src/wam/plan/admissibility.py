"""The one geometric admissibility filter shared by every policy (paper: "Geometric Candidate
Construction and Admissibility").

An action ``a`` is admissible in state ``s_t`` (``a`` in ``A_legal(s_t)``) when

1. its seven normalized components are finite and lie in ``[-1, 1]``;
2. its entry, cutting-start and cutting-end points ``e``, ``b``, ``c`` lie inside the workspace
   ``Omega = [0, 60]^2`` m;
3. its approach-corridor height ``h_cor`` (the highest terrain sampled 6-11 m behind ``e`` over
   +-1.65 m about the heading, computed by the environment's planner) is at most 0.25 m;
4. its capacity-limited swept volume ``min(G, C)`` is at least 0.05 m^3;
5. its entry point lies within 9 m of the previous one, except on the first scoop or after two
   consecutive scoops that loaded less than 0.25 m^3 (the machine may then relocate).

Candidate sets additionally need distinct members: ``min_u |a - u|_2 >= delta_a = 0.02`` in normalized
action space (:func:`select_distinct`). The rules are pure functions over the plan quantities so a
proposal mechanism only has to call the planner once per batch (``env.plan_batch``) and this module.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wam.geometry.action import ACTION_DIM

__all__ = [
    "RULES",
    "AdmissibilityConfig",
    "AdmissibilityReport",
    "DecisionState",
    "PlanQuantities",
    "check",
    "check_plans",
    "config_for_env",
    "entry_displacement_m",
    "is_distinct",
    "select_distinct",
]

RULES: tuple[str, ...] = ("finite_in_range", "in_workspace", "corridor", "swept_volume", "entry_displacement")


@dataclass(frozen=True)
class AdmissibilityConfig:
    """Thresholds of the filter (paper values; SI units).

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


@dataclass(frozen=True)
class DecisionState:
    """What the filter needs to know about the episode so far.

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
        """Read the state of a :class:`wam.datagen.minslope.MinSlopeEnv` (or anything with its attributes)."""
        prev = getattr(env, "prev_entry_xy", None)
        if prev is not None:
            prev = (float(prev[0]), float(prev[1]))
        return cls(int(env.scoop_index), prev, int(getattr(env, "low_volume_streak", 0)))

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
        """Stack the fields of ``ScoopPlan`` objects (``e_xy``, ``b_xy``, ``c_xy``, ``corridor_height_m``,
        ``swept_volume_m3``)."""

        def stack(name):
            return np.asarray(
                [np.asarray(getattr(p, name), dtype=np.float64) for p in plans], dtype=np.float64
            )

        if len(plans) == 0:
            empty = np.zeros((0, 2))
            return cls(empty, empty, empty, np.zeros(0), np.zeros(0))
        return cls(
            stack("e_xy").reshape(-1, 2),
            stack("b_xy").reshape(-1, 2),
            stack("c_xy").reshape(-1, 2),
            stack("corridor_height_m").reshape(-1),
            stack("swept_volume_m3").reshape(-1),
        )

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

    def first_violation(self, i: int) -> str | None:
        """Name of the first rule candidate ``i`` violates, None if it is admissible."""
        for name in RULES:
            if not self.rules[name][i]:
                return name
        return None


def config_for_env(env, config: AdmissibilityConfig | None = None) -> AdmissibilityConfig:
    """``config`` (default thresholds when None) with the environment's bucket capacity C."""
    from dataclasses import replace

    config = config or AdmissibilityConfig()
    cap = getattr(env, "capacity_m3", None)
    return config if cap is None or cap == config.capacity_m3 else replace(config, capacity_m3=float(cap))


def entry_displacement_m(e_xy: np.ndarray, state: DecisionState) -> np.ndarray:
    """Distance d_e of each entry point from the previous entry point [m]; 0 on the first scoop."""
    e_xy = np.asarray(e_xy, dtype=np.float64).reshape(-1, 2)
    if state.first_scoop:
        return np.zeros(len(e_xy))
    return np.hypot(e_xy[:, 0] - state.prev_entry_xy[0], e_xy[:, 1] - state.prev_entry_xy[1])


def check(
    actions: np.ndarray,
    quantities: PlanQuantities,
    state: DecisionState,
    *,
    config: AdmissibilityConfig = AdmissibilityConfig(),
) -> AdmissibilityReport:
    """Apply the five admissibility rules to ``N`` candidate actions ``(N, 7)`` and their plan quantities."""
    a = np.asarray(actions, dtype=np.float64).reshape(-1, ACTION_DIM)
    if len(a) != len(quantities):
        raise ValueError(f"{len(a)} actions but {len(quantities)} plan quantities")
    finite = np.all(np.isfinite(a), axis=1)
    with np.errstate(invalid="ignore"):
        in_range = finite & np.all(np.abs(a) <= 1.0, axis=1)
        pts = np.stack([quantities.e_xy, quantities.b_xy, quantities.c_xy], axis=1)  # (N, 3, 2)
        in_ws = np.all(np.isfinite(pts), axis=(1, 2)) & np.all(
            (pts >= config.workspace_min_m) & (pts <= config.workspace_max_m), axis=(1, 2)
        )
        corridor = quantities.corridor_height_m <= config.max_corridor_height_m
        volume = quantities.capacity_limited_volume(config.capacity_m3) >= config.min_swept_volume_m3
        d_e = entry_displacement_m(quantities.e_xy, state)
        relocation_allowed = state.first_scoop or state.low_volume_streak >= config.relocation_streak
        displacement = (
            np.ones(len(a), dtype=bool) if relocation_allowed else d_e <= config.max_entry_displacement_m
        )
    rules = {
        "finite_in_range": in_range,
        "in_workspace": in_ws,
        "corridor": corridor,
        "swept_volume": volume,
        "entry_displacement": displacement,
    }
    admissible = np.logical_and.reduce([rules[r] for r in RULES])
    return AdmissibilityReport(rules, admissible, d_e)


def check_plans(
    actions: np.ndarray,
    plans: Sequence,
    state: DecisionState,
    *,
    config: AdmissibilityConfig = AdmissibilityConfig(),
) -> AdmissibilityReport:
    """:func:`check` on ``ScoopPlan`` objects (as returned by ``env.plan_batch``)."""
    return check(actions, PlanQuantities.from_plans(plans), state, config=config)


def is_distinct(a: np.ndarray, accepted: np.ndarray, *, delta: float = 0.02) -> bool:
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
    delta: float = 0.02,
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
