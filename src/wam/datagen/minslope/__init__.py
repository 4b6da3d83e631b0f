"""MinSlope: the fast height-field excavation simulator (piles, materials, scoops, relaxation).

The environment the planner, SAC and the dataset generator use::

    from wam.datagen.minslope import MATERIALS, MinSlopeEnv, geometries
    env = MinSlopeEnv(geometries("train")[0], MATERIALS["dry_sand"], seed=0)
    result = env.step(env.heuristic_action())
"""

from __future__ import annotations

from wam.datagen.minslope.cutting import LoaderSpec
from wam.datagen.minslope.env import LOW_VOLUME_M3, MinSlopeEnv, ScoopResult, admissible_mask
from wam.datagen.minslope.materials import MATERIALS, Material, material
from wam.datagen.minslope.piles import (
    FAMILIES,
    PileSpec,
    geometries,
    test_configurations,
    training_configurations,
    validation_configurations,
)

__all__ = [
    "FAMILIES",
    "LOW_VOLUME_M3",
    "MATERIALS",
    "LoaderSpec",
    "Material",
    "MinSlopeEnv",
    "PileSpec",
    "ScoopResult",
    "admissible_mask",
    "geometries",
    "material",
    "test_configurations",
    "training_configurations",
    "validation_configurations",
]
