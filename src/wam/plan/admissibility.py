"""The policy-facing side of the one admissibility filter.

The rules and their thresholds live in :mod:`wam.geometry.admissibility` (shared with the MinSlope
environment's heuristic and the dataset behaviour policy); this module re-exports them under the names
the planner has always used and adds what a policy needs on top: the environment's bucket capacity in
the thresholds (:func:`config_for_env`) and the filter applied to ``env.plan_batch`` output
(:func:`check_plans`). A proposal mechanism plans its batch once and calls :func:`check_plans`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wam.geometry.admissibility import (
    DEFAULT_CONFIG,
    RULES,
    AdmissibilityConfig,
    AdmissibilityReport,
    DecisionState,
    PlanQuantities,
    check,
    entry_displacement_m,
    is_distinct,
    select_distinct,
)
from wam.plan.protocol import PlanningEnv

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


def config_for_env(env: PlanningEnv, config: AdmissibilityConfig | None = None) -> AdmissibilityConfig:
    """``config`` (default thresholds when None) with the environment's bucket capacity C [m^3]."""
    return (config or AdmissibilityConfig()).with_capacity(env.capacity_m3)


def check_plans(
    actions: np.ndarray,
    plans: Sequence,
    state: DecisionState,
    *,
    config: AdmissibilityConfig = DEFAULT_CONFIG,
) -> AdmissibilityReport:
    """:func:`check` on ``ScoopPlan`` objects (as returned by ``env.plan_batch``)."""
    return check(actions, PlanQuantities.from_plans(plans), state, config=config)
