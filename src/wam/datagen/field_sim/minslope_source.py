"""Scoops for simulated loader logs from the MinSlope height-field simulator.

The loader digs one MinSlope pile (iron-ore fines by default, the paper's real site) with the
environment's productive heuristic; when the pile is depleted the next pile of the list is built.
"""

from __future__ import annotations

import numpy as np

from wam.datagen.field_sim.log import Scoop
from wam.datagen.minslope.env import MinSlopeEnv
from wam.datagen.minslope.materials import material
from wam.datagen.minslope.piles import geometries

__all__ = ["MinSlopeScoops"]


class MinSlopeScoops:
    """A :class:`wam.datagen.field_sim.log.ScoopSource` over MinSlope piles.

    Args:
        seed: Seeds the pile order, the episodes and the heuristic's choices.
        material_name: A :data:`wam.datagen.minslope.materials.MATERIALS` name.
        split: Which pile geometries to dig ("train", "val" or "test").
    """

    def __init__(self, *, seed: int, material_name: str = "iron_ore_fines", split: str = "train"):
        self.rng = np.random.default_rng([seed, 0x464C])
        self.material = material(material_name)
        self.piles = geometries(split)
        self.order = self.rng.permutation(len(self.piles))
        self.seed = int(seed)
        self.k = 0
        self.env = self._new_env()

    def _new_env(self) -> MinSlopeEnv:
        pile = self.piles[int(self.order[self.k % len(self.order)])]
        env = MinSlopeEnv(pile, self.material, seed=self.seed * 1000 + self.k)
        self.k += 1
        return env

    def next_scoop(self) -> Scoop:
        if self.env.done:
            self.env = self._new_env()
        action = self.env.heuristic_action(self.rng)
        result = self.env.step(action)
        return Scoop(result.pre, result.post, result.plan.trajectory, float(result.volume_m3))
