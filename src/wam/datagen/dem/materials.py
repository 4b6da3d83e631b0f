"""wam materials as DEM contact parameters (the MinSlope presets mapped to spheres).

A preset's repose angle is set by its particle friction and rolling resistance, its cohesive
strength by a pull per contact; ``python -m wam.datagen.dem.calibrate`` measures the repose angle
and packing fraction they give (docs/dem.md). ``packing_fraction`` turns the solid volume of loaded
particles into the bulk volume of the label.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

from wam.datagen.minslope.materials import MATERIALS, Material
from wam.errors import InputError

__all__ = ["DEM_PRESETS", "DemMaterial", "dem_material"]


@dataclass(frozen=True)
class DemMaterial:
    """Contact parameters of one granular material (SI units).

    Attributes:
        name: The MinSlope preset it stands for.
        bulk_density_kg_m3: Bulk density of the preset [kg/m^3]; the spheres' solid density is this
            over ``packing_fraction``.
        packing_fraction: Solid share of a settled bed [-] (calibrated).
        friction: Particle-particle Coulomb friction coefficient [-].
        rolling_friction: Rolling-resistance coefficient (torque = coefficient * r * normal force) [-].
        wall_friction: Particle-ground and particle-wall friction [-].
        wall_rolling_friction: Rolling resistance on the ground and the walls [-]: a floor of
            packed grains, not a polished plane, on which a sphere does not roll away freely.
        bucket_friction: Particle-steel friction, tan of the preset's wall friction angle [-].
        cohesion_pa: Bulk cohesion of the preset [Pa]; a contact pulls with ``cohesion_pa * (2 r)^2``.
        restitution: Normal coefficient of restitution [-] (sets the dashpot).
        overlap: Overlap under a 5 m column over the radius [-] (sets the normal stiffness).
        nominal_repose_deg: The preset's repose angle [deg], the calibration goal.
    """

    name: str
    bulk_density_kg_m3: float
    packing_fraction: float
    friction: float
    rolling_friction: float
    wall_friction: float
    wall_rolling_friction: float
    bucket_friction: float
    cohesion_pa: float
    restitution: float = 0.3
    overlap: float = 0.05
    nominal_repose_deg: float = float("nan")

    @property
    def solid_density_kg_m3(self) -> float:
        return self.bulk_density_kg_m3 / self.packing_fraction

    @property
    def damping_ratio(self) -> float:
        """Dashpot damping ratio of the restitution: ``-ln e / sqrt(pi^2 + ln^2 e)``."""
        le = math.log(self.restitution)
        return -le / math.sqrt(math.pi**2 + le * le)

    def normal_stiffness(self, radius_m: float) -> float:
        """Spring constant [N/m] giving ``overlap * r`` under the weight of a 5 m column on (2r)^2."""
        return self.bulk_density_kg_m3 * 9.81 * 5.0 * 4.0 * radius_m / self.overlap

    def contact_time_s(self, radius_m: float) -> float:
        """Duration of a collision of two mean spheres [s]; the time step is a fraction of it."""
        m = self.solid_density_kg_m3 * 4.0 / 3.0 * math.pi * radius_m**3
        return math.pi * math.sqrt(0.5 * m / self.normal_stiffness(radius_m))

    def with_(self, **changes: Any) -> DemMaterial:
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# Grain parameters per preset from docs/dem.md's calibration (six or more poured heaps per preset at
# radius 0.15 m, every sphere at rest). Sliding friction is the grains' surface friction; rolling
# resistance stands for their shape (the lever arm of an off-centre contact, mu_r r_eff: rounder
# sand, angular fines, crushed gravel); moist sand is dry sand's grains with the preset's capillary
# cohesion and a little more rolling resistance (liquid bridges resist rolling). The label's packing
# fraction lies between the map fraction of a settled bed (0.53-0.57) and its packing (0.59-0.63): a
# scoop's map drop is smaller than its load's bulk volume (the bucket loosens the surface), and with
# these the labels of a pile's later scoops stand within a few per cent of the drop (docs/dem.md).
_CONTACT = {  # friction, rolling friction, packing fraction
    "dry_sand": (0.80, 0.50, 0.59),
    "gravel": (1.00, 1.05, 0.56),
    "iron_ore_fines": (0.80, 0.90, 0.58),
    "moist_sand": (0.80, 0.55, 0.58),
}
# Ground and section walls: a bed of packed grains (the section walls stand for the cut-away pile).
# A sphere seated in the hollows of such a bed must climb out of them to slide or roll, so it holds
# at least as well as grain on grain; a smoother floor (friction 0.6) let a heap's toe slide out and
# capped gravel near 33 degrees.
GROUND_FRICTION = 1.0
GROUND_ROLLING_FRICTION = 1.0


def _preset(m: Material) -> DemMaterial:
    mu, mu_r, phi = _CONTACT[m.name]
    return DemMaterial(m.name, m.bulk_density_kg_m3, phi, mu, mu_r, wall_friction=GROUND_FRICTION,
                       wall_rolling_friction=GROUND_ROLLING_FRICTION,
                       bucket_friction=math.tan(m.wall_friction_rad), cohesion_pa=m.cohesion_pa,
                       nominal_repose_deg=m.repose_angle_deg)


DEM_PRESETS: dict[str, DemMaterial] = {name: _preset(m) for name, m in MATERIALS.items()}


def dem_material(material: Material | str) -> DemMaterial:
    """The DEM parameters of a MinSlope preset (by name or :class:`Material`)."""
    name = material if isinstance(material, str) else material.name
    try:
        return DEM_PRESETS[name]
    except KeyError:
        raise InputError(f"unknown material {name!r}; known: {', '.join(DEM_PRESETS)}") from None
