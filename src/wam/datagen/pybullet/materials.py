"""Sphere materials of the pybullet domain, calibrated to the MinSlope presets' angles of repose.

Rigid spheres have no cohesion, so the angle at which a slumped pile comes to rest is set by the
contact friction and, above all, by rolling friction (smooth spheres with sliding friction alone
stand at ~20 degrees whatever the friction). :data:`REPOSE_CALIBRATION` is the measured flank angle
at rest of a slumped cone against the dimensionless rolling-friction coefficient at one sliding
friction and :data:`SOLVER_ITERATIONS` contact-solver iterations (``python -m
wam.datagen.pybullet.calibrate``, docs/chrono.md); each preset takes the
coefficient interpolated at its MinSlope repose angle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wam.datagen.minslope.materials import MATERIALS, Material

__all__ = ["PACKING_FRACTION", "PYBULLET_PRESETS", "REPOSE_CALIBRATION", "SOLVER_ITERATIONS",
           "SphereMaterial", "sphere_material"]

# Random packing of near-monodisperse spheres (physics.md: 0.55-0.64): the bulk density of a preset
# over this gives the spheres' solid density, and the converter's loaded volume uses it back.
PACKING_FRACTION = 0.6
SLIDING_FRICTION = 0.6
# (rolling-friction coefficient, flank angle [deg] at rest) at SLIDING_FRICTION, radius 0.18 m +- 10 %,
# SOLVER_ITERATIONS: ``python -m wam.datagen.pybullet.calibrate`` (docs/chrono.md). Below 0.05 the cones
# never come to rest (they keep flowing slowly; the angle is the one after 13 s).
SOLVER_ITERATIONS = 100
REPOSE_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.005, 27.7),
    (0.01, 33.6),
    (0.02, 35.7),
    (0.05, 37.1),
    (0.1, 37.6),
    (0.3, 39.5),
    (1.0, 39.9),
    (3.0, 40.8),
)


@dataclass(frozen=True)
class SphereMaterial:
    """Contact parameters of one preset's spheres (pybullet: friction coefficients, kg/m^3)."""

    name: str
    solid_density_kg_m3: float
    friction: float
    rolling_friction: float  # dimensionless; the torque coefficient is this times the radius
    wall_friction: float
    repose_angle_deg: float  # the MinSlope preset's angle the calibration aims at

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def rolling_friction_for(angle_deg: float, table=REPOSE_CALIBRATION) -> float:
    """The rolling-friction coefficient whose measured repose angle is ``angle_deg`` (linear in the table)."""
    mu, ang = np.array(table, float).T
    return float(np.interp(angle_deg, ang, mu))


def sphere_material(m: Material, *, table=REPOSE_CALIBRATION) -> SphereMaterial:
    """The pybullet spheres of a MinSlope material."""
    return SphereMaterial(m.name, m.bulk_density_kg_m3 / PACKING_FRACTION, SLIDING_FRICTION,
                          rolling_friction_for(m.repose_angle_deg, table), float(np.tan(m.wall_friction_rad)),
                          m.repose_angle_deg)


PYBULLET_PRESETS = {name: sphere_material(m) for name, m in MATERIALS.items()}
