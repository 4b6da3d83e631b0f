"""Error models of the loader's proprioceptive sensors: RTK pose, angle sensors, volume labels.

- RTK: a first-order Gauss-Markov error (correlation time ``tau_s``) plus white noise, per axis, as
  RTK fixes drift slowly rather than jump independently at every epoch.
- Angle sensors: Gaussian noise, then quantisation to the encoder's resolution.
- Volume labels: the image-based estimate, relative plus absolute Gaussian error, and lost labels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["AngleSensorModel", "RtkModel", "VolumeLabelModel"]


@dataclass(frozen=True)
class RtkModel:
    """RTK error model (SI). Horizontal and vertical position errors, heading error."""

    sigma_h_m: float = 0.010
    sigma_v_m: float = 0.015
    sigma_yaw_rad: float = float(np.deg2rad(0.08))
    white_m: float = 0.004
    tau_s: float = 10.0

    def errors(self, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Errors ``(N, 4)`` (dx, dy, dz [m], dyaw [rad]) at increasing times ``t_s``."""
        t = np.asarray(t_s, dtype=np.float64)
        sig = np.array([self.sigma_h_m, self.sigma_h_m, self.sigma_v_m, self.sigma_yaw_rad])
        out = np.empty((t.size, 4))
        state = rng.normal(0.0, sig)
        prev = t[0] if t.size else 0.0
        for k in range(t.size):
            a = np.exp(-(t[k] - prev) / self.tau_s)
            state = a * state + np.sqrt(1.0 - a * a) * rng.normal(0.0, sig)
            out[k] = state
            prev = t[k]
        out[:, :3] += rng.normal(0.0, self.white_m, (t.size, 3))
        return out


@dataclass(frozen=True)
class AngleSensorModel:
    """Boom and bucket angle sensor: noise then quantisation [rad]."""

    sigma_rad: float = float(np.deg2rad(0.1))
    resolution_rad: float = float(2 * np.pi / 4096)  # a 12-bit absolute encoder

    def measure(self, angle_rad: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        noisy = np.asarray(angle_rad, dtype=np.float64) + rng.normal(0.0, self.sigma_rad, np.shape(angle_rad))
        return np.round(noisy / self.resolution_rad) * self.resolution_rad


@dataclass(frozen=True)
class VolumeLabelModel:
    """Image-based loaded-volume estimate: ``V (1 + e_rel) + e_abs``, lost with ``p_missing``."""

    sigma_rel: float = 0.05
    sigma_abs_m3: float = 0.08
    p_missing: float = 0.05

    def sigma_m3(self, volume_m3: float) -> float:
        """Standard deviation of the label error for a true volume [m^3]."""
        return float(np.hypot(self.sigma_rel * volume_m3, self.sigma_abs_m3))

    def label(self, volume_m3: float, rng: np.random.Generator) -> float | None:
        """The logged label, or None where the estimate was lost."""
        if rng.random() < self.p_missing:
            return None
        v = volume_m3 * (1.0 + rng.normal(0.0, self.sigma_rel)) + rng.normal(0.0, self.sigma_abs_m3)
        return max(float(v), 0.0)
