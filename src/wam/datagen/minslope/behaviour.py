"""The behaviour policy of the MinSlope datasets: covers the action space and still depletes piles.

Each scoop is, with probability ``uniform_fraction``, a uniform admissible action (uniform in
[-1, 1]^7, redrawn up to ``uniform_tries`` times until it passes the paper's geometric admissibility
rules); otherwise a *stratum-targeted* heuristic action: a target loaded-volume stratum is drawn
(five strata of V / C from empty to full, weighted by ``stratum_weights``), and of ``candidates``
random actions near the face anchor the admissible one whose predicted load (fill efficiency x swept
volume, capped by what the bucket keeps) is closest to the stratum's centre is executed. Uniform
actions give coverage, targeted ones a balanced spread of loads from empty to full, and the
productive targets deplete the pile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wam.datagen.minslope.cutting import carry_limits_m3
from wam.datagen.minslope.env import MinSlopeEnv, admissible_mask
from wam.geometry.action import ACTION_DIM, sample_near_anchor, to_physical

__all__ = ["N_STRATA", "BehaviourPolicy", "volume_stratum"]

N_STRATA = 5


def volume_stratum(volume_m3: np.ndarray, capacity_m3: float) -> np.ndarray:
    """Loaded-volume stratum 0..4 of V / C (0 empty ... 4 full; V = C falls in stratum 4)."""
    g = np.asarray(volume_m3, dtype=np.float64) / capacity_m3
    return np.clip(np.floor(g * N_STRATA), 0, N_STRATA - 1).astype(np.int64)


@dataclass
class BehaviourPolicy:
    """Mixture of uniform admissible and stratum-targeted heuristic actions.

    Attributes:
        uniform_fraction: Probability of a uniform admissible action [-].
        stratum_weights: Relative weights of the five target strata (empty .. full).
        candidates: Random candidates per heuristic decision.
        uniform_tries: Draws per uniform decision before falling back to the heuristic.
    """

    uniform_fraction: float = 0.3
    stratum_weights: tuple[float, ...] = (1.8, 0.9, 0.9, 1.0, 1.5)
    candidates: int = 16
    uniform_tries: int = 6

    def __post_init__(self):
        if not 0.0 <= self.uniform_fraction <= 1.0:
            raise ValueError(f"uniform_fraction must lie in [0, 1], got {self.uniform_fraction}")
        if len(self.stratum_weights) != N_STRATA or min(self.stratum_weights) < 0:
            raise ValueError(f"stratum_weights needs {N_STRATA} non-negative weights")

    def __call__(self, env: MinSlopeEnv, rng: np.random.Generator) -> tuple[np.ndarray, str]:
        """The next action and its kind (``"uniform"`` or ``"targeted"``)."""
        if rng.uniform() < self.uniform_fraction:
            a = rng.uniform(-1.0, 1.0, size=(self.uniform_tries, ACTION_DIM))
            ok = admissible_mask(env.plan_batch(a), env)
            if ok.any():
                return a[int(np.argmax(ok))], "uniform"
        return self.targeted(env, rng), "targeted"

    def targeted(self, env: MinSlopeEnv, rng: np.random.Generator) -> np.ndarray:
        w = np.asarray(self.stratum_weights, dtype=np.float64)
        k = int(rng.choice(N_STRATA, p=w / w.sum()))
        target = (k + 0.5) / N_STRATA * env.capacity_m3
        a = sample_near_anchor(rng, self.candidates)
        # Cutting length and depth centred on the target (shallow short cuts for small loads, long
        # deep ones for full buckets), half of them spanning the whole range.
        centre = -1.0 + 2.0 * k / (N_STRATA - 1)
        spread = 0.25 if k in (0, N_STRATA - 1) else 0.5
        half = self.candidates // 2
        a[:half, 3:5] = np.clip(centre + rng.uniform(-spread, spread, size=(half, 2)), -1.0, 1.0)
        a[half:, 3:5] = rng.uniform(-1.0, 1.0, size=(self.candidates - half, 2))
        plans = env.plan_batch(a)
        ok = admissible_mask(plans, env)
        pred = self._predicted_loads(env, to_physical(a), np.array([p.swept_volume_m3 for p in plans]))
        score = np.abs(pred - target)
        if ok.any():
            score = np.where(ok, score, np.inf)
        else:
            score = -np.array([p.swept_volume_m3 for p in plans])
        return a[int(np.argmin(score))]

    @staticmethod
    def _predicted_loads(env: MinSlopeEnv, phys: np.ndarray, swept_m3: np.ndarray) -> np.ndarray:
        """Predicted loaded volume [m^3] of candidates (physical actions ``(N, 7)``), all at once:
        fill efficiency x swept volume, capped by what the bucket keeps after lift."""
        lo = env.loader
        # Depth-scaled efficiency at the cut's mean layer depth (about 0.8 d_max with the ramps).
        d = 0.8 * phys[:, 4]
        gain = (lo.fill_depth_ref_m + lo.fill_depth_half_m) / lo.fill_depth_ref_m
        depth = (d / (d + lo.fill_depth_half_m)) * gain
        eta = np.minimum(env.material.fill_efficiency(phys[:, 5]) * depth, 1.0)
        _, keep = carry_limits_m3(env.bucket, env.material, lo, phys[:, 6])
        return np.minimum(eta * swept_m3, keep)
