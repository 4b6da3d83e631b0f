"""What a planner may ask of a domain: the planning environment as a typed protocol.

Every policy of :mod:`wam.plan.policies`, the proposal sets (:mod:`wam.plan.proposals`,
:mod:`wam.plan.geometric`) and the closed loop (:mod:`wam.plan.closed_loop`) talk to an
environment only through :class:`PlanningEnv`: the current terrain, a side-effect-free
``plan_batch`` that says what actions would do, and ``step`` that executes one. Any domain that
offers these (MinSlope's :class:`wam.datagen.minslope.MinSlopeEnv` does; a DEM or Chrono pile can)
is planned on without the planner importing it. The protocols are ``runtime_checkable`` so a
domain's test can assert conformance with ``isinstance``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.trajectory import BucketTrajectory

__all__ = ["PlannedScoop", "PlanningEnv", "ScoopOutcome"]


@runtime_checkable
class PlannedScoop(Protocol):
    """What one action would do on the current terrain (world frame, SI units).

    The fields are those the admissibility rules read
    (:meth:`wam.geometry.admissibility.PlanQuantities.from_plans`) plus the bucket trajectory a
    world model is given.
    """

    action: np.ndarray  # normalized action (7,)
    e_xy: np.ndarray  # entry point [m] (2,)
    b_xy: np.ndarray  # cutting start [m] (2,)
    c_xy: np.ndarray  # cutting end [m] (2,)
    swept_volume_m3: float  # G(H_t, a) before the capacity limit [m^3]
    corridor_height_m: float  # approach-corridor height h_cor [m]

    @property
    def trajectory(self) -> BucketTrajectory: ...


@runtime_checkable
class ScoopOutcome(Protocol):
    """The part of an executed scoop the closed loop records."""

    volume_m3: float  # loaded volume V_t [m^3]
    remaining_ratio: float  # rho after the scoop [-]


@runtime_checkable
class PlanningEnv(Protocol):
    """A pile being dug, as a planner sees it.

    Optional decision state read with defaults by
    :meth:`wam.geometry.admissibility.DecisionState.from_env` (``scoop_index``, ``prev_entry_xy``,
    ``low_volume_streak``) is not part of the protocol; a domain without it plans every scoop as a
    first scoop.
    """

    bucket: Bucket
    max_scoops: int  # the environment's own scoop limit per episode

    @property
    def terrain(self) -> HeightGrid:
        """The current terrain (may be a read-only view)."""
        ...

    @property
    def heights(self) -> np.ndarray:
        """``terrain.z`` without a copy [m]."""
        ...

    @property
    def capacity_m3(self) -> float:
        """Bucket capacity C [m^3], the admissibility volume rule's reference."""
        ...

    @property
    def remaining_ratio(self) -> float:
        """rho: remaining pile volume over the initial one [-]."""
        ...

    @property
    def done(self) -> bool: ...

    @property
    def success(self) -> bool:
        """The episode reached its residual threshold."""
        ...

    def reset(self) -> HeightGrid: ...

    def plan_batch(self, actions: np.ndarray) -> list[PlannedScoop]:
        """What each normalized action ``(N, 7)`` would do; no side effects on the environment."""
        ...

    def step(self, action: np.ndarray) -> ScoopOutcome:
        """Execute one normalized action ``(7,)``."""
        ...
