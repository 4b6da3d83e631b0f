"""MinSlope adapter: executed scoops (:class:`wam.datagen.minslope.ScoopResult`) -> schema samples.

The simulator's pre- and post-scoop terrains are exact world height grids (no NaN), its loaded
volume is exact, and its action is the normalized 7-D action, so every array comes from the shared
geometry of :func:`wam.adapters.core.make_sample`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from wam.adapters.core import make_sample, stack_samples
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.roi import RoiSpec

__all__ = ["MINSLOPE_TAU_H_M", "episode_samples", "scoop_sample"]

# Changed-region threshold tau_H of MinSlope [m]: cuts are 0.2-0.55 m deep, while an avalanche's
# far tail changes the surface by millimetres; 2 cm keeps the slide but not the tail.
MINSLOPE_TAU_H_M = 0.02


def scoop_sample(result, *, episode: int, step: int, bucket: Bucket = DEFAULT_BUCKET,
                 spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """The schema arrays (all but ``split``) of one executed MinSlope scoop."""
    return make_sample(
        result.pre, result.post, result.plan.trajectory, bucket=bucket, spec=spec,
        volume_m3=float(result.volume_m3), volume_valid=True, action=result.plan.action,
        episode=episode, step=step, remaining_ratio=float(result.remaining_ratio_before),
    )


def episode_samples(results: Sequence, *, episode: int, bucket: Bucket = DEFAULT_BUCKET,
                    spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """All scoops of an episode, stacked with the sample axis first."""
    return stack_samples([scoop_sample(r, episode=episode, step=k, bucket=bucket, spec=spec)
                          for k, r in enumerate(results)])
