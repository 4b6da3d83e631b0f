"""MPM adapter: a simulated Newton-MPM scoop (:class:`wam.datagen.mpm.scoop.ScoopOutcome`) -> sample.

The pre- and post-scoop maps are bank-volume heights of the settled particles
(:func:`wam.datagen.mpm.scoop.surface`); the loaded volume is the bulk volume of the particles in the
bucket at the end of the lift, in the same ``s^3`` a particle, so the map's drop closes on it.
Everything else is the shared geometry of :func:`wam.adapters.core.make_sample`.
"""

from __future__ import annotations

import numpy as np

from wam.adapters.core import make_sample
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket

__all__ = ["MPM_TAU_H_M", "outcome_sample"]

# Changed-region threshold tau_H of the MPM domain [m]: half a coarse particle (0.2 m), below
# which a map of particles only shows particle-scale jitter.
MPM_TAU_H_M = 0.1


def outcome_sample(outcome, *, bucket: Bucket = DEFAULT_BUCKET, action: np.ndarray | None, episode: int,
                   step: int, remaining_ratio: float = float("nan"), spec="roi10") -> dict[str, np.ndarray]:
    """The schema arrays of one MPM scoop (all but ``split``)."""
    return make_sample(outcome.pre, outcome.post, outcome.trajectory, bucket=bucket, spec=spec,
                       volume_m3=float(outcome.loaded_volume_m3), volume_valid=True, action=action,
                       episode=episode, step=step, remaining_ratio=remaining_ratio)
