"""MinSlopeEnv: one pile, one material, scoops until the pile is depleted (the planner's environment).

State: the terrain (float64 heights on Omega), the face anchor, the scoop count, the previous entry
point, the low-volume streak. A scoop (:meth:`MinSlopeEnv.step`) plans the path of the action
(:mod:`wam.geometry.scoop_path`), cuts, fills, pushes and spills (:mod:`.cutting`), relaxes the
touched region to the repose angle (:mod:`.relax`), and removes the loaded volume from the workspace.

The face anchor is a world point on the work face. The action's lateral offset shifts the approach
line from it; after a scoop that met the face the anchor moves to that scoop's cutting start b, so it
follows the executed scoops along the face. After two consecutive scoops loading less than 0.25 m^3
(the relocation streak of the admissibility rules) the machine relocates: the anchor jumps to the
thickest remaining slice of the pile (the y band of one bucket width holding the most material).

An episode ends when the remaining volume is at most ``residual_threshold`` of the initial volume
(success) or after ``max_scoops`` scoops.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from wam.datagen.minslope.cutting import LoaderSpec, execute_cut
from wam.datagen.minslope.materials import Material
from wam.datagen.minslope.piles import PileSpec
from wam.datagen.minslope.relax import relax, relax_box
from wam.geometry.action import ACTION_DIM, sample_near_anchor
from wam.geometry.admissibility import (
    AdmissibilityConfig,
    DecisionState,
    PlanQuantities,
    check,
)
from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid, workspace_grid
from wam.geometry.scoop_path import (
    DEFAULT_CONFIG,
    ScoopPathConfig,
)
from wam.geometry.scoop_plan import ScoopPlan, plan_scoops

__all__ = ["LOW_VOLUME_M3", "MinSlopeEnv", "ScoopResult"]

_ADMISSIBILITY = AdmissibilityConfig()
# The relocation dynamics follow the admissibility rule that lifts the entry-displacement limit.
LOW_VOLUME_M3 = _ADMISSIBILITY.low_volume_m3
RELOCATION_STREAK = _ADMISSIBILITY.relocation_streak
_WORKSPACE = workspace_grid()


@dataclass
class ScoopResult:
    """An executed scoop.

    Attributes:
        volume_m3: Loaded volume V_t, removed from the workspace [m^3].
        pre, post: Terrain before and after (relaxed) the scoop (read-only arrays; copy to edit).
        plan: The plan that was executed.
        diagnostics: drive_energy_J, max_pitch_deg, max_roll_deg, max_slip, swept_volume_m3,
            corridor_height_m, entry_displacement_m, cut/pushed/spilled volumes, fill efficiency, ...
        remaining_ratio_before, remaining_ratio: rho before and after the scoop.
        done, success: Episode state after the scoop.
    """

    volume_m3: float
    pre: HeightGrid
    post: HeightGrid
    plan: ScoopPlan
    diagnostics: dict[str, Any]
    remaining_ratio_before: float
    remaining_ratio: float
    done: bool
    success: bool


class MinSlopeEnv:
    """A MinSlope depletion episode on one pile of one material.

    Args:
        pile: The pile geometry.
        material: The bulk material (repose angle, density, ...).
        seed: Episode seed: the surface roughness and the initial anchor jitter.
        bucket: The bucket (C = heaped capacity, 6 m^3 by default).
        max_scoops: Episode length limit.
        residual_threshold: Success when remaining / initial volume <= this.
        loader: Machine constants (mass, traction, payload, berm sizes).
        path_config: Constants of the path generator.
        roughness_m: Amplitude of the seeded surface roughness added before relaxing [m].
    """

    def __init__(
        self,
        pile: PileSpec,
        material: Material,
        *,
        seed: int,
        bucket: Bucket | None = None,
        max_scoops: int = 1600,
        residual_threshold: float = 0.10,
        loader: LoaderSpec | None = None,
        path_config: ScoopPathConfig = DEFAULT_CONFIG,
        roughness_m: float = 0.04,
    ):
        self.pile = pile
        self.material = material
        self.seed = int(seed)
        self.bucket = bucket if bucket is not None else Bucket()
        self.max_scoops = int(max_scoops)
        self.residual_threshold = float(residual_threshold)
        self.loader = loader if loader is not None else LoaderSpec()
        self.path_config = path_config
        self.roughness_m = float(roughness_m)
        self.capacity_m3 = float(self.bucket.heaped_capacity_m3)
        self._res = _WORKSPACE.resolution_m
        self.reset()

    # ---- state -------------------------------------------------------------------------------
    def reset(self) -> HeightGrid:
        """Rebuild the pile (same seed: the same episode) and return the initial terrain."""
        rng = np.random.default_rng([self.seed, 0x4D53])
        z = np.array(self.pile.build(self.material).z, dtype=np.float64, order="C")
        if self.roughness_m > 0:
            # Smooth roughness on the pile only (coarse noise, bilinearly refined), then relaxed:
            # no two resets of different seeds give the same surface.
            coarse = rng.normal(0.0, self.roughness_m, size=(31, 31))
            fine = ndimage.zoom(coarse, 300 / 31, order=1)[:300, :300]
            on_pile = z > 0.3
            z = np.where(on_pile, np.maximum(z + fine, 0.0), z)
            seeds = np.flatnonzero(np.pad(on_pile, 1)[:-2, 1:-1] | on_pile | np.pad(on_pile, 1)[2:, 1:-1])
            relax(z, seeds, resolution_m=self._res, repose_angle_rad=self.material.repose_angle_rad)
        self._z = z
        self._planned = None
        self.initial_volume_m3 = self._volume()
        self.scoop_index = 0
        self.prev_entry_xy: tuple[float, float] | None = None
        self.low_volume_streak = 0
        self.loaded_total_m3 = 0.0
        self.done = False
        self.success = False
        self._rng = np.random.default_rng([self.seed, 0x48])
        self.anchor_xy = self._relocation_anchor()
        self.anchor_xy[1] += float(rng.uniform(-1.0, 1.0))
        return self.terrain

    def _volume(self) -> float:
        return float(self._z.sum()) * self._res * self._res

    @property
    def terrain(self) -> HeightGrid:
        """The current terrain (a copy; 300 x 300 float64 on Omega)."""
        return workspace_grid(self._z.copy())

    @property
    def heights(self) -> np.ndarray:
        """Read-only view of the current heights (no copy; changes with the next scoop)."""
        v = self._z.view()
        v.flags.writeable = False
        return v

    @property
    def remaining_volume_m3(self) -> float:
        """Terrain volume left in Omega [m^3] (initial minus loaded: the dynamics conserve the rest)."""
        return self.initial_volume_m3 - self.loaded_total_m3

    @property
    def remaining_ratio(self) -> float:
        return self.remaining_volume_m3 / self.initial_volume_m3

    def snapshot(self) -> dict[str, Any]:
        """The full mutable state (restores with :meth:`restore`; about 0.7 MB)."""
        return {
            "z": self._z.copy(),
            "anchor_xy": self.anchor_xy.copy(),
            "scoop_index": self.scoop_index,
            "prev_entry_xy": self.prev_entry_xy,
            "low_volume_streak": self.low_volume_streak,
            "loaded_total_m3": self.loaded_total_m3,
            "done": self.done,
            "success": self.success,
            "rng": self._rng.bit_generator.state,
        }

    def restore(self, snap: dict[str, Any]) -> None:
        self._z = snap["z"].copy()
        self._planned = None
        self.anchor_xy = snap["anchor_xy"].copy()
        self.scoop_index = snap["scoop_index"]
        self.prev_entry_xy = snap["prev_entry_xy"]
        self.low_volume_streak = snap["low_volume_streak"]
        self.loaded_total_m3 = snap["loaded_total_m3"]
        self.done = snap["done"]
        self.success = snap["success"]
        self._rng.bit_generator.state = snap["rng"]

    def _relocation_anchor(self) -> np.ndarray:
        """Centre of the bucket-wide y band holding the most material, at its mass-weighted x."""
        col = self._z.sum(axis=0)
        band = max(1, round(self.bucket.outer_width_m / self._res))
        smooth = np.convolve(col, np.ones(band), mode="same")
        j = int(np.argmax(smooth))
        xs, ys = _WORKSPACE.cell_centers()
        w = self._z[:, j]
        x = float((xs * w).sum() / w.sum()) if w.sum() > 0 else 30.0
        return np.array([x, float(ys[j])])

    # ---- planning ----------------------------------------------------------------------------
    def plan_batch(self, actions: np.ndarray) -> list[ScoopPlan]:
        """Plans of N normalized actions ``(N, 7)`` on the current terrain (no side effects)."""
        a = np.atleast_2d(np.asarray(actions, dtype=np.float64))
        if a.ndim != 2 or a.shape[1] != ACTION_DIM:
            raise ValueError(f"actions must have shape (N, {ACTION_DIM}), got {np.shape(actions)}")
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        grid = HeightGrid(self._z, 0.0, 0.0, self._res)
        plans = plan_scoops(grid, a, anchor_xy=self.anchor_xy, bucket=self.bucket,
                            capacity_m3=self.capacity_m3, state=DecisionState.from_env(self),
                            config=self.path_config)
        # Remembered for step(): the behaviour policy plans its candidates, then executes one of
        # them, which need not be planned twice. Invisible otherwise (no state changes).
        self._planned = (self._plan_key(), a.copy(), plans)
        return plans

    def _plan_key(self) -> tuple:
        """Everything a plan depends on besides the terrain (which only step/reset/restore change)."""
        return (id(self._z), self.scoop_index, tuple(np.asarray(self.anchor_xy, dtype=np.float64).tolist()),
                self.prev_entry_xy, id(self.path_config), id(self.bucket))

    def _remembered_plan(self, action: np.ndarray) -> ScoopPlan | None:
        if self._planned is None:
            return None
        key, actions, plans = self._planned
        if key != self._plan_key():
            return None
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        hits = np.flatnonzero(np.all(actions == a, axis=1)) if a.shape == (ACTION_DIM,) else []
        return plans[int(hits[0])] if len(hits) else None

    def plan(self, action: np.ndarray) -> ScoopPlan:
        """The plan of one normalized action (no side effects)."""
        return self.plan_batch(np.asarray(action, dtype=np.float64).reshape(1, ACTION_DIM))[0]

    # ---- acting ------------------------------------------------------------------------------
    def step(self, action: np.ndarray) -> ScoopResult:
        """Execute one scoop; returns the loaded volume, pre/post terrain and diagnostics."""
        if self.done:
            raise RuntimeError("the episode is over; call reset()")
        plan = self._remembered_plan(action) or self.plan(action)
        path = plan.path
        rho_before = self.remaining_ratio
        # One terrain copy per scoop: the scoop works on a fresh copy, and the arrays before and
        # after are handed out read-only (this scoop's post is the next scoop's pre), never changed.
        pre = workspace_grid(_read_only(self._z))
        self._z = self._z.copy()
        cut = execute_cut(
            self._z,
            path,
            terrain=pre,
            material=self.material,
            bucket=self.bucket,
            loader=self.loader,
            approach_speed_m_s=self.path_config.approach_speed_m_s,
            cut_speed_m_s=self.path_config.cut_speed_m_s,
        )
        moved = relax_box(
            self._z, cut.touched_box, resolution_m=self._res, repose_angle_rad=self.material.repose_angle_rad
        )
        post = workspace_grid(_read_only(self._z))
        volume = cut.loaded_m3
        self.loaded_total_m3 += volume
        rho = self.remaining_ratio
        self.low_volume_streak = self.low_volume_streak + 1 if volume < LOW_VOLUME_M3 else 0
        self.prev_entry_xy = (float(plan.e_xy[0]), float(plan.e_xy[1]))
        if self.low_volume_streak >= RELOCATION_STREAK:
            self.anchor_xy = self._relocation_anchor()
        elif plan.face_found:
            self.anchor_xy = plan.b_xy.copy()
        self.scoop_index += 1
        self._planned = None
        self.success = rho <= self.residual_threshold
        self.done = self.success or self.scoop_index >= self.max_scoops
        diagnostics = {
            "drive_energy_J": cut.drive_energy_j,
            "max_pitch_deg": float(np.degrees(np.max(np.abs(path.machine_pitch_rad)))),
            "max_roll_deg": float(np.degrees(np.max(np.abs(path.machine_roll_rad)))),
            "max_slip": cut.max_slip,
            "max_draft_N": cut.max_draft_n,
            "swept_volume_m3": plan.swept_volume_m3,
            "capacity_limited_swept_m3": plan.capacity_limited_volume_m3,
            "corridor_height_m": plan.corridor_height_m,
            "entry_displacement_m": plan.entry_displacement_m,
            "cut_m3": cut.cut_m3,
            "pushed_ahead_m3": cut.pushed_ahead_m3,
            "pushed_side_m3": cut.pushed_side_m3,
            "spilled_m3": cut.spilled_m3,
            "fill_efficiency": cut.fill_efficiency,
            "fill_factor": volume / self.capacity_m3,
            "relaxed_cells": int(moved),
            "face_found": plan.face_found,
            "in_workspace": plan.in_workspace,
            "lift_height_m": float(path.trajectory.lip_xyz[-1, 2]),
            "e_xy": plan.e_xy.copy(),
            "b_xy": plan.b_xy.copy(),
            "c_xy": plan.c_xy.copy(),
        }
        return ScoopResult(volume, pre, post, plan, diagnostics, rho_before, rho, self.done, self.success)

    # ---- a productive heuristic ---------------------------------------------------------------
    def heuristic_action(
        self, rng: np.random.Generator | None = None, *, target_fill: float = 0.85, candidates: int = 24
    ) -> np.ndarray:
        """A productive admissible action: of ``candidates`` random ones near the face anchor, the one
        whose capacity-limited swept volume is closest to ``target_fill * C`` (entry moves cost a little).
        """
        rng = self._rng if rng is None else rng
        a = sample_near_anchor(rng, candidates)
        plans = self.plan_batch(a)
        ok = admissible_mask(plans, self)
        g = np.array([p.capacity_limited_volume_m3 for p in plans])
        disp = np.array([p.entry_displacement_m for p in plans])
        score = np.abs(g - target_fill * self.capacity_m3) + 0.05 * disp
        if ok.any():
            score = np.where(ok, score, np.inf)
        else:
            score = -g  # nothing admissible: take the largest swept volume
        return a[int(np.argmin(score))]


def _read_only(z: np.ndarray) -> np.ndarray:
    v = z.view()
    v.flags.writeable = False
    return v


def admissible_mask(plans: list[ScoopPlan], env: MinSlopeEnv) -> np.ndarray:
    """Which plans pass the paper's geometric admissibility rules (:mod:`wam.geometry.admissibility`,
    the same filter every planner policy uses) in the environment's current state, ``(N,)`` bool."""
    if not plans:
        return np.zeros(0, dtype=bool)
    actions = np.array([p.action for p in plans], dtype=np.float64)
    config = _ADMISSIBILITY.with_capacity(env.capacity_m3)
    report = check(actions, PlanQuantities.from_plans(plans), DecisionState.from_env(env), config=config)
    return report.admissible
