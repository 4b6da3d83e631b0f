"""The 7-D scoop action and its affine map to physical quantities (paper Table I).

A normalized action ``a`` lies in ``[-1, 1]^7`` with coordinates, in order::

    heading, lateral_offset, approach_distance, cutting_length,
    max_cutting_depth, speed_scale, curl_angle

Each coordinate maps to its physical value by ``q = q_min + (a + 1) / 2 * (q_max - q_min)``.
Physical values are SI: angles in radians, lengths in metres, the speed scale dimensionless.
This module is the only place the ranges are written down.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ACTION_DIM",
    "ACTION_HIGH",
    "ACTION_LOW",
    "ACTION_NAMES",
    "ACTION_UNITS",
    "PhysicalAction",
    "sample_near_anchor",
    "to_normalized",
    "to_physical",
]

ACTION_NAMES: tuple[str, ...] = (
    "heading",
    "lateral_offset",
    "approach_distance",
    "cutting_length",
    "max_cutting_depth",
    "speed_scale",
    "curl_angle",
)
ACTION_UNITS: tuple[str, ...] = ("rad", "m", "m", "m", "m", "1", "rad")
ACTION_DIM = len(ACTION_NAMES)

# Paper Table I, converted to SI.
ACTION_LOW = np.array(
    [np.deg2rad(165.0), -1.25, 3.0, 2.5, 0.20, 0.70, np.deg2rad(44.0)], dtype=np.float64
)
ACTION_HIGH = np.array(
    [np.deg2rad(195.0), 1.25, 5.0, 4.5, 0.55, 1.15, np.deg2rad(52.0)], dtype=np.float64
)
ACTION_LOW.setflags(write=False)
ACTION_HIGH.setflags(write=False)


def to_physical(a: np.ndarray) -> np.ndarray:
    """Map normalized actions ``[..., 7]`` in ``[-1, 1]`` to SI physical values ``[..., 7]``.

    Values outside ``[-1, 1]`` are mapped affinely, not clipped: admissibility decides what is legal.
    """
    a = np.asarray(a, dtype=np.float64)
    if a.shape[-1] != ACTION_DIM:
        raise ValueError(f"action must have {ACTION_DIM} components on its last axis, got shape {a.shape}")
    return ACTION_LOW + (a + 1.0) * 0.5 * (ACTION_HIGH - ACTION_LOW)


def to_normalized(q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`to_physical`: SI physical values ``[..., 7]`` to normalized ``[..., 7]``."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape[-1] != ACTION_DIM:
        raise ValueError(f"action must have {ACTION_DIM} components on its last axis, got shape {q.shape}")
    return 2.0 * (q - ACTION_LOW) / (ACTION_HIGH - ACTION_LOW) - 1.0


@dataclass(frozen=True)
class PhysicalAction:
    """One scoop action in SI units.

    Attributes:
        heading_rad: Approach heading in the world frame [rad]; pi is the nominal approach along -x.
        lateral_offset_m: Shift of the approach line from the face anchor, along the face [m].
        approach_distance_m: Distance from the entry point e to the cutting start b [m].
        cutting_length_m: Distance from the cutting start b to the cutting end c [m].
        max_cutting_depth_m: Deepest cutting-edge depth below the pre-scoop surface [m].
        speed_scale: Multiplier on the nominal travel speed [-].
        curl_angle_rad: Bucket curl at the end of the cut [rad].
    """

    heading_rad: float
    lateral_offset_m: float
    approach_distance_m: float
    cutting_length_m: float
    max_cutting_depth_m: float
    speed_scale: float
    curl_angle_rad: float

    @classmethod
    def from_normalized(cls, a: np.ndarray) -> PhysicalAction:
        return cls(*(float(v) for v in to_physical(np.asarray(a).reshape(ACTION_DIM))))

    def to_array(self) -> np.ndarray:
        return np.array(
            [
                self.heading_rad,
                self.lateral_offset_m,
                self.approach_distance_m,
                self.cutting_length_m,
                self.max_cutting_depth_m,
                self.speed_scale,
                self.curl_angle_rad,
            ]
        )

    def to_normalized(self) -> np.ndarray:
        return to_normalized(self.to_array())


def sample_near_anchor(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random normalized actions for a productive scoop: near-nominal heading, full lateral range,
    deep-ish long-ish cuts, generous curl."""
    a = rng.uniform(-1.0, 1.0, size=(n, ACTION_DIM))
    a[:, 0] = np.clip(rng.normal(0.0, 0.35, size=n), -1.0, 1.0)
    a[:, 3] = rng.uniform(-0.4, 1.0, size=n)
    a[:, 4] = rng.uniform(-0.4, 1.0, size=n)
    a[:, 6] = rng.uniform(0.0, 1.0, size=n)
    return a
