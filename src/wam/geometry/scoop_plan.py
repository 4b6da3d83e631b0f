"""Plans of scoops on a terrain: what each action's path would sweep, without doing it.

:func:`plan_scoops` is the one place a batch of actions becomes :class:`ScoopPlan` records (the
quantities the admissibility rules read, and the full path on demand); MinSlope's environment and the
planner's look-ahead on a predicted terrain both plan through it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from wam.geometry.admissibility import DecisionState, entry_displacement_m, inside_workspace
from wam.geometry.bucket import Bucket
from wam.geometry.edge_strip import swept_volumes
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import (
    DEFAULT_CONFIG,
    ScoopPath,
    ScoopPathConfig,
    ScoopProfiles,
    path_from_profiles,
    scoop_profiles,
)
from wam.geometry.trajectory import BucketTrajectory

__all__ = ["ScoopPlan", "plan_scoops"]


@dataclass
class ScoopPlan:
    """What an action would do on a terrain, without doing it (any domain's plan of a scoop).

    Attributes:
        action: The normalized action ``(7,)`` as given.
        e_xy, b_xy, c_xy: Entry, cutting-start and cutting-end points [m].
        swept_volume_m3: G(H_t, a): terrain volume above the cutting edge's path [m^3].
        corridor_height_m: h_cor [m].
        entry_displacement_m: Distance from the previous entry point (0 for the first scoop) [m].
        in_workspace: e, b and c all lie in Omega.
        face_found: The approach line met the face.
        capacity_m3: Bucket capacity C [m^3].
    """

    action: np.ndarray
    e_xy: np.ndarray
    b_xy: np.ndarray
    c_xy: np.ndarray
    swept_volume_m3: float
    corridor_height_m: float
    entry_displacement_m: float
    in_workspace: bool
    face_found: bool
    capacity_m3: float
    _profiles: ScoopProfiles = field(repr=False, compare=False)
    _row: int = field(repr=False, compare=False)
    _config: ScoopPathConfig = field(repr=False, compare=False, default=DEFAULT_CONFIG)

    @property
    def capacity_limited_volume_m3(self) -> float:
        """min(G, C) [m^3]."""
        return min(self.swept_volume_m3, self.capacity_m3)

    @cached_property
    def path(self) -> ScoopPath:
        """The full path (edge profile, attitude, trajectory), built on first use."""
        return path_from_profiles(self._profiles, self._row, config=self._config)

    @property
    def trajectory(self) -> BucketTrajectory:
        return self.path.trajectory


def plan_scoops(terrain: HeightGrid, actions: np.ndarray, *, anchor_xy: np.ndarray, bucket: Bucket,
                capacity_m3: float, state: DecisionState,
                config: ScoopPathConfig = DEFAULT_CONFIG) -> list[ScoopPlan]:
    """Plans of N normalized actions ``(N, 7)`` on ``terrain`` from the face anchor ``anchor_xy`` [m].

    ``state`` gives the previous entry point the entry displacement is measured from.
    """
    a = np.atleast_2d(np.asarray(actions, dtype=np.float64))
    prof = scoop_profiles(terrain, a, anchor_xy, config=config)
    g = swept_volumes(terrain, prof, bucket=bucket)
    inside = inside_workspace(np.stack([prof.e_xy, prof.b_xy, prof.c_xy], axis=1))
    disp = entry_displacement_m(prof.e_xy, state)
    return [
        ScoopPlan(
            action=a[k].copy(),
            e_xy=prof.e_xy[k].copy(),
            b_xy=prof.b_xy[k].copy(),
            c_xy=prof.c_xy[k].copy(),
            swept_volume_m3=float(g[k]),
            corridor_height_m=float(prof.corridor_height_m[k]),
            entry_displacement_m=float(disp[k]),
            in_workspace=bool(inside[k]),
            face_found=bool(prof.face_found[k]),
            capacity_m3=capacity_m3,
            _profiles=prof,
            _row=k,
            _config=config,
        )
        for k in range(len(a))
    ]
