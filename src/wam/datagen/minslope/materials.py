"""Bulk materials of the MinSlope piles, calibrated to handbook values (physics.md).

A :class:`Material` carries what the height-field dynamics need: bulk density (mass of a loaded
volume), cohesion and internal friction (cutting resistance, Rankine passive pressure), bucket-wall
friction and velocity drag (fill efficiency and draft force), and the angle of repose that the
relaxation enforces. The repose angle is the loose, critical-state angle and sits below the peak
internal friction angle of a dense packing, as it does for real granular media. Each material also
carries the handbook range of its fill factor (carried volume over the ISO 7546 heaped capacity): easy
materials (sand, stockpiles, moist loam) load 1.0-1.1 of heaped capacity on real loaders, average ones
0.85-0.95; the bucket keeps at most the top of that range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["MATERIALS", "Material", "material"]


@dataclass(frozen=True)
class Material:
    """One bulk material (SI units; angles in radians).

    Attributes:
        name: Identifier (``"dry_sand"``).
        bulk_density_kg_m3: Loose bulk density rho [kg/m^3].
        cohesion_pa: Apparent cohesion c [Pa]; moisture gives sand a few kPa.
        internal_friction_rad: Peak internal friction angle phi [rad].
        wall_friction_rad: Soil-steel (bucket wall) friction angle delta [rad].
        velocity_drag: Dimensionless rate sensitivity: the fraction of fill efficiency lost, and of
            inertial draft gained, per unit of speed scale above nominal [-].
        repose_angle_rad: Angle of repose theta enforced by the relaxation [rad].
        base_fill_efficiency: Fraction of the cut material that enters the bucket at nominal speed and
            a 25-degree wall friction angle, before the bucket is full [-].
        fill_factor_range: Handbook fill factors (carried volume over heaped capacity) of a full
            scoop, (low, high) [-]; the bucket keeps at most ``high`` of its heaped capacity.
    """

    name: str
    bulk_density_kg_m3: float
    cohesion_pa: float
    internal_friction_rad: float
    wall_friction_rad: float
    velocity_drag: float
    repose_angle_rad: float
    base_fill_efficiency: float
    fill_factor_range: tuple[float, float] = (0.85, 1.0)

    def __post_init__(self):
        if not 0.0 < self.repose_angle_rad < math.radians(60.0):
            raise ValueError(f"material {self.name}: repose angle must lie in (0, 60) degrees")
        if self.repose_angle_rad > self.internal_friction_rad:
            raise ValueError(f"material {self.name}: repose angle above the peak friction angle")
        if not 0.0 < self.base_fill_efficiency <= 1.0:
            raise ValueError(f"material {self.name}: base fill efficiency must lie in (0, 1]")
        lo, hi = self.fill_factor_range
        if not 0.0 < lo <= hi <= 1.5:
            raise ValueError(f"material {self.name}: fill factor range must satisfy 0 < low <= high <= 1.5")

    @property
    def max_fill_factor(self) -> float:
        """Most the bucket keeps, as a fraction of its heaped capacity [-]."""
        return self.fill_factor_range[1]

    @property
    def repose_angle_deg(self) -> float:
        return math.degrees(self.repose_angle_rad)

    @property
    def unit_weight_n_m3(self) -> float:
        """gamma = rho g [N/m^3]."""
        return self.bulk_density_kg_m3 * 9.81

    def fill_efficiency(self, speed_scale):
        """Fraction of the cut volume that enters a not-yet-full bucket at ``speed_scale`` [-].

        Higher wall friction resists the flow of material up the bucket floor; faster travel pushes
        more of the failure wedge ahead of the lip instead of into the bucket (velocity drag).
        ``speed_scale`` may be a float (gives a float) or an array (gives an array).
        """
        wall = 0.6 * (math.tan(self.wall_friction_rad) - math.tan(math.radians(25.0)))
        speed = self.velocity_drag * (np.asarray(speed_scale, dtype=np.float64) - 1.0)
        eta = np.minimum(1.0, np.maximum(0.3, self.base_fill_efficiency - wall - speed))
        return float(eta) if eta.ndim == 0 else eta

    def with_(self, **changes) -> Material:
        """A copy with some fields changed (for sensitivity studies)."""
        return replace(self, **changes)


def _m(name, rho, c, phi_deg, delta_deg, drag, repose_deg, eta, fill):
    return Material(
        name, rho, c, math.radians(phi_deg), math.radians(delta_deg), drag, math.radians(repose_deg), eta,
        fill,
    )


# Repose angles inside the handbook ranges of physics.md: dry sand 30-35 (34 the usual value), gravel
# up to 45, iron-ore fines 35-40, moisture raises them. Bulk densities: dry sand 1600, loose gravel
# 1520, iron-ore fines about 2200-2400 loose, moist sand a little above dry sand. Fill factors: sand
# is easy loading (Komatsu 1.0-1.1), moist sand loads like moist loam (Caterpillar 1.00-1.10), gravel
# is average loading (0.85-0.95; 12 mm aggregate about 0.90); ore fines are taken as average loading
# (the handbooks give no ore figure; a 6 m^3 bucket of them is payload-limited to 0.91 anyway).
MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        _m("dry_sand", 1600.0, 0.0, 38.0, 24.0, 0.20, 34.0, 0.88, (1.00, 1.10)),
        _m("gravel", 1520.0, 0.0, 44.0, 28.0, 0.15, 40.0, 0.84, (0.85, 0.95)),
        _m("iron_ore_fines", 2300.0, 500.0, 42.0, 27.0, 0.25, 37.0, 0.87, (0.85, 0.95)),
        _m("moist_sand", 1750.0, 3000.0, 42.0, 30.0, 0.30, 39.0, 0.92, (1.00, 1.10)),
    )
}


def material(name: str) -> Material:
    """The named material of :data:`MATERIALS`; a clear error names the known ones."""
    try:
        return MATERIALS[name]
    except KeyError:
        from wam.errors import InputError

        raise InputError(f"unknown material {name!r}; known: {', '.join(MATERIALS)}") from None
