"""The episode plan shared by the pile domains: which pile, material and seed each episode digs.

MinSlope (:mod:`wam.datagen.minslope.generate`) and the particle domains
(:mod:`wam.datagen.particle_piles`) both plan their episodes as a list of :class:`EpisodeSpec` over the
MinSlope pile geometries and materials; each domain decides its own split pattern, material rotation and
seeds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from wam.datagen.minslope.materials import Material
    from wam.datagen.minslope.piles import PileSpec

__all__ = ["EpisodeSpec"]


@dataclass(frozen=True)
class EpisodeSpec:
    """One planned episode.

    Attributes:
        episode: Episode id in the store.
        split: ``"train"``, ``"val"`` or ``"test"`` (the pile geometry's split).
        pile: The pile geometry.
        material: The material.
        seed: The episode's seed (surface roughness, behaviour policy).
    """

    episode: int
    split: str
    pile: PileSpec
    material: Material
    seed: int

    def context(self) -> dict:
        """The episode's identity for the store's episode context."""
        return {"pile": self.pile.name, "family": self.pile.family, "material": self.material.name,
                "seed": int(self.seed)}
