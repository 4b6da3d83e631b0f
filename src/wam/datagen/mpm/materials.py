"""wam materials as Newton implicit-MPM parameters, and the repose-angle calibration table.

Newton's implicit MPM bounds the deviatoric stress by a Drucker-Prager cone,
``|dev sigma| <= yield_stress + friction * p`` in its own tensor-to-vector scaling, so its
``friction`` is *not* ``tan(phi)``. The map from a repose angle to ``friction`` is measured: a
cone of particles steeper than any repose angle slumps on a rough ground until it is at rest and
its flank angle is read off its top surface (:func:`wam.datagen.mpm.calibrate.measure_repose_angle`). The
measured table is :data:`REPOSE_CALIBRATION` (cohesionless); cohesion holds a pile steeper, so the
cohesive presets have their own tables, measured with their cohesion as simulated
(:data:`REPOSE_CALIBRATION_BY_COHESION`, at 0.2 m particles); the grid of 0.1 m particles holds a
pile at another angle, so it has its own tables (:data:`REPOSE_CALIBRATION_BY_SPACING`);
:func:`friction_for_repose` interpolates them.

Cohesion c [Pa] enters as ``yield_stress = sqrt(2) * c``: in simple shear the Frobenius norm of
the deviatoric stress is ``sqrt(2) * tau``, and Mohr-Coulomb gives ``tau = c`` at zero pressure.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from wam.errors import InputError

__all__ = [
    "CALIBRATION_SPACING_M",
    "FINE_REST_FLOOR_TOLERANCE_DEG",
    "MPM_PRESETS",
    "REPOSE_CALIBRATION",
    "REPOSE_CALIBRATION_BY_COHESION",
    "REPOSE_CALIBRATION_BY_SPACING",
    "REST_FLOOR_TOLERANCE_DEG",
    "MpmMaterial",
    "friction_for_repose",
    "mpm_material",
    "repose_calibration",
    "repose_for_friction",
]

# (Newton friction, flank angle at rest [deg]) measured by ``python -m wam.datagen.mpm.calibrate`` on
# the CPU with the COARSE settings (0.2 m particles, 0.4 m voxels, dt 1/30 s, 24 iterations, PIC,
# 100 Pa numerical cohesion): a 3 m cone built with a 45-degree flank slumps until every particle is
# slower than 0.03 m/s (docs/mpm.md). Only piles at rest are in the table. Below friction 0.695 no
# cone came to rest within 8 s (0.69: 33.1 deg and 0.031 m/s at 8 s; 0.68: 32.9 deg; 0.66: 30.1 deg,
# 0.074 m/s; 0.62: 23.0 deg, 0.13 m/s): the response steps from creeping to locked there, so no
# friction holds a pile at rest below 36.7 deg at this resolution (:data:`REST_FLOOR_TOLERANCE_DEG`).
REPOSE_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.695, 36.7),
    (0.700, 37.8),
    (0.720, 41.4),
    (0.730, 41.7),
    (0.750, 43.0),
)
# An angle up to this far below a table's lowest angle at rest takes that entry's friction: the pile
# then stands at most this much steeper than asked (dry sand: 36.7 for 34 deg).
REST_FLOOR_TOLERANCE_DEG = 3.0


# The same protocol at rest with iron-ore fines' 500 Pa (plus the 100 Pa numerical cohesion), built at
# 45 degrees, 2-core CPU (docs/mpm.md). Friction 0.62 read 38.05 deg, below 0.60's 38.1 (noise of
# the locking): left out, so the table is monotone. Lower frictions were not measured.
IRON_ORE_FINES_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.580, 37.4),
    (0.600, 38.1),
    (0.660, 42.6),
    (0.680, 42.8),
)
# The earlier protocol (a 50-degree cone, the angle read after 4 s whether at rest or not) with moist
# sand's 3000 Pa (plus the 100 Pa numerical cohesion), measured on the 2-core CPU (docs/mpm.md); not
# re-measured at rest: the preset as used (friction 0.076) built at 45 degrees comes to rest at 37.2
# deg. Cohesion holds the 3 m cone far steeper: at friction 0.836 (39 deg in the old cohesionless
# table) it stood at 48 deg, and 3000 Pa (c / rho g H = 0.06) holds 48 deg down to friction 0.3; its
# 39 degrees need a friction of only 0.08, so its angle is held by cohesion and depends on the pile's
# height.
MOIST_SAND_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.000, 31.0),
    (0.050, 35.8),
    (0.070, 37.5),
    (0.080, 39.9),
    (0.090, 40.7),
    (0.100, 41.2),
    (0.120, 42.0),
    (0.150, 43.2),
    (0.200, 44.7),
    (0.300, 48.2),
)
# Calibration table per material cohesion [Pa] (the MinSlope materials' 0, 500 and 3000 Pa).
REPOSE_CALIBRATION_BY_COHESION: dict[float, tuple[tuple[float, float], ...]] = {
    0.0: REPOSE_CALIBRATION,
    500.0: IRON_ORE_FINES_CALIBRATION,
    3000.0: MOIST_SAND_CALIBRATION,
}


# The same protocol at rest at 0.1 m particles (FINE: 0.2 m voxels, 28292 particles), seed 0, 2-core CPU
# (docs/mpm.md). Cohesionless (dry sand's density): the step from creeping to locked lies between
# friction 0.6925 (37.7 deg, 0.053 m/s at 8 s) and 0.695 as at 0.2 m, but the finer grid locks the cone
# 2 degrees steeper (0.69: 37.6 deg, 0.685: 34.2, 0.68: 30.2, 0.66: 26.8, none at rest), so no friction
# holds a cohesionless pile at rest below 38.9 deg at 0.1 m (FINE_REST_FLOOR_TOLERANCE_DEG).
FINE_REPOSE_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.695, 38.9),
    (0.700, 39.4),
    (0.710, 41.8),
    (0.720, 42.2),
)
# Iron-ore fines' 500 Pa at 0.1 m: cohesion holds the finer cone *less* steep than at 0.2 m (0.58: 32.3
# deg, 37.4 at 0.2 m); every cone at rest within 2.1 s.
FINE_IRON_ORE_FINES_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.540, 25.0),
    (0.580, 32.3),
    (0.595, 37.3),
    (0.600, 38.3),
    (0.620, 41.4),
    (0.660, 42.9),
)
# Moist sand's 3000 Pa at 0.1 m, at rest from 45 degrees (0.2 m keeps its earlier 50-degree table);
# every cone at rest within 1.6 s.
FINE_MOIST_SAND_CALIBRATION: tuple[tuple[float, float], ...] = (
    (0.076, 32.0),
    (0.120, 36.1),
    (0.150, 38.6),
    (0.200, 41.6),
)
# At 0.1 m dry sand (34 deg) takes the lowest friction at rest, 0.695, and stands 4.9 degrees steep.
FINE_REST_FLOOR_TOLERANCE_DEG = 5.0

# Calibration tables per particle spacing [m], each per cohesion [Pa]: the tables above are measured at
# 0.2 m (COARSE); at 0.1 m (FINE) the finer grid holds a pile at another angle for the same friction,
# so its own measured tables replace them there. A spacing without tables (or a cohesion without a
# table at a spacing) uses the 0.2 m tables, not calibrated there.
CALIBRATION_SPACING_M = 0.2  # the particle spacing of REPOSE_CALIBRATION_BY_COHESION [m]
_Table = tuple[tuple[float, float], ...]
REPOSE_CALIBRATION_BY_SPACING: dict[float, dict[float, _Table]] = {
    CALIBRATION_SPACING_M: REPOSE_CALIBRATION_BY_COHESION,
    0.1: {0.0: FINE_REPOSE_CALIBRATION, 500.0: FINE_IRON_ORE_FINES_CALIBRATION,
          3000.0: FINE_MOIST_SAND_CALIBRATION},
}
# How far below a table's lowest angle at rest an angle may be and take that row's friction, per spacing.
_REST_FLOOR_TOLERANCE_BY_SPACING = {CALIBRATION_SPACING_M: REST_FLOOR_TOLERANCE_DEG,
                                    0.1: FINE_REST_FLOOR_TOLERANCE_DEG}


def repose_calibration(spacing_m: float = CALIBRATION_SPACING_M) -> dict[float, _Table]:
    """The calibration table per cohesion [Pa] used at particle spacing ``spacing_m`` [m]."""
    return {**REPOSE_CALIBRATION_BY_COHESION,
            **REPOSE_CALIBRATION_BY_SPACING.get(round(float(spacing_m), 6), {})}


def _table_name(cohesion_pa: float, spacing_m: float) -> str:
    key = round(float(spacing_m), 6)
    if key != CALIBRATION_SPACING_M and cohesion_pa in REPOSE_CALIBRATION_BY_SPACING.get(key, {}):
        return f"REPOSE_CALIBRATION_BY_SPACING[{key:g}][{cohesion_pa:.0f}]"
    return "REPOSE_CALIBRATION" if cohesion_pa == 0 else f"REPOSE_CALIBRATION_BY_COHESION[{cohesion_pa:.0f}]"


def _table(cohesion_pa: float, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    rows = repose_calibration(spacing_m)[cohesion_pa]
    mu = np.array([m for m, _ in rows])
    angle = np.array([a for _, a in rows])
    return mu, angle


def _bracket(cohesion_pa: float) -> tuple[float, float, float]:
    """The calibrated cohesions around ``cohesion_pa`` and the interpolation weight of the upper one."""
    known = sorted(REPOSE_CALIBRATION_BY_COHESION)
    if not known[0] <= cohesion_pa <= known[-1]:
        raise InputError(
            f"cohesion {cohesion_pa:.0f} Pa is outside the calibrated cohesions "
            f"{known[0]:.0f}-{known[-1]:.0f} Pa "
            "of wam.datagen.mpm.materials.REPOSE_CALIBRATION_BY_COHESION"
        )
    hi = next(c for c in known if c >= cohesion_pa)
    lo = max(c for c in known if c <= cohesion_pa)
    return lo, hi, 0.0 if hi == lo else (cohesion_pa - lo) / (hi - lo)


def _friction_one(repose_angle_deg: float, cohesion_pa: float, spacing_m: float) -> float:
    mu, angle = _table(cohesion_pa, spacing_m)
    tolerance = _REST_FLOOR_TOLERANCE_BY_SPACING.get(round(float(spacing_m), 6), REST_FLOOR_TOLERANCE_DEG)
    if angle[0] - tolerance <= repose_angle_deg < angle[0]:
        return float(mu[0])  # no measured friction holds the pile at rest lower (see the tables)
    if not angle[0] <= repose_angle_deg <= angle[-1]:
        raise InputError(
            f"repose angle {repose_angle_deg:.1f} deg is outside the calibrated range "
            f"{angle[0]:.0f}-{angle[-1]:.0f} deg of wam.datagen.mpm.materials."
            f"{_table_name(cohesion_pa, spacing_m)}"
        )
    return float(np.interp(repose_angle_deg, angle, mu))


def friction_for_repose(repose_angle_deg: float, *, cohesion_pa: float = 0.0,
                        spacing_m: float = CALIBRATION_SPACING_M) -> float:
    """Newton ``friction`` whose settled pile of cohesion ``cohesion_pa`` [Pa] stands at ``repose_angle_deg``.

    Interpolated in the measured table of that cohesion at particle spacing ``spacing_m`` [m]
    (:data:`REPOSE_CALIBRATION_BY_SPACING`); between two calibrated cohesions the two tables'
    frictions are interpolated linearly in cohesion (not measured).
    """
    lo, hi, w = _bracket(float(cohesion_pa))
    f_lo = _friction_one(repose_angle_deg, lo, spacing_m)
    return f_lo if w == 0.0 else (1.0 - w) * f_lo + w * _friction_one(repose_angle_deg, hi, spacing_m)


def repose_for_friction(friction: float, *, cohesion_pa: float = 0.0,
                        spacing_m: float = CALIBRATION_SPACING_M) -> float:
    """Settled repose angle [deg] the calibration tables predict for a Newton ``friction``, cohesion
    [Pa] and particle spacing [m]."""
    lo, hi, w = _bracket(float(cohesion_pa))
    a_lo = float(np.interp(friction, *_table(lo, spacing_m)))
    return a_lo if w == 0.0 else (1.0 - w) * a_lo + w * float(np.interp(friction, *_table(hi, spacing_m)))


@dataclass(frozen=True)
class MpmMaterial:
    """One granular material in Newton's implicit-MPM parameters.

    Attributes:
        name: Material name (the wam/MinSlope name where it comes from one).
        bulk_density_kg_m3: Loose bulk density; each particle carries ``bulk_density * spacing^3``.
        packing_fraction: Solid fraction of the bulk; bulk volume = solid volume / packing fraction.
        repose_angle_deg: Angle of repose the preset is calibrated to [deg].
        friction: Newton ``mpm:friction`` (the Drucker-Prager slope, not tan(phi)).
        cohesion_pa: Cohesion c [Pa]; Newton's ``yield_stress`` is ``sqrt(2) * c``.
        young_modulus_pa: Newton ``mpm:young_modulus`` [Pa]; very stiff is the inelastic limit.
        poisson_ratio: Newton ``mpm:poisson_ratio``.
        bucket_friction: Coulomb friction of the steel bucket on the material.
        ground_friction: Coulomb friction of the ground plane on the material.
        numerical_cohesion_pa: A small cohesion added to every material [Pa]: without it the
            zero-pressure surface layer creeps for ever (measured: a 45-degree cone loses ~1 deg/s).
        viscosity_pa_s: Newton ``mpm:viscosity`` [Pa s]: a shear stress proportional to the strain
            rate on top of the yield stress (a Bingham term: rate-dependent strength, no effect at rest).
        dilatancy: Newton ``mpm:dilatancy`` (0-1): share of the plastic shear rate that opens volume.
        hardening: Newton ``mpm:hardening``: when positive, the cohesion and the compressive cap
            are scaled by ``sinh(-hardening * ln Jp)`` of the plastic volume ratio ``Jp``: zero at
            the starting packing (no strength until the material compacts), growing as it compacts;
            0 leaves both constant.
    """

    name: str
    bulk_density_kg_m3: float
    packing_fraction: float
    repose_angle_deg: float
    friction: float
    cohesion_pa: float = 0.0
    young_modulus_pa: float = 1.0e15
    poisson_ratio: float = 0.3
    bucket_friction: float = 0.4
    ground_friction: float = 0.8
    numerical_cohesion_pa: float = 100.0
    viscosity_pa_s: float = 0.0
    dilatancy: float = 0.0
    hardening: float = 0.0

    def __post_init__(self):
        if not (self.bulk_density_kg_m3 > 0 and 0 < self.packing_fraction <= 1 and self.friction >= 0):
            raise InputError(
                f"MPM material {self.name!r}: density, packing fraction and friction must be positive"
            )
        if self.cohesion_pa < 0:
            raise InputError(f"MPM material {self.name!r}: cohesion must be >= 0 Pa, got {self.cohesion_pa}")

    @property
    def solid_density_kg_m3(self) -> float:
        return self.bulk_density_kg_m3 / self.packing_fraction

    @property
    def yield_stress_pa(self) -> float:
        return math.sqrt(2.0) * (self.cohesion_pa + self.numerical_cohesion_pa)

    def newton_parameters(self) -> dict[str, float]:
        """The per-particle ``model.mpm.*`` values this material sets."""
        return {
            "friction": float(self.friction),
            "yield_stress": float(self.yield_stress_pa),
            "young_modulus": float(self.young_modulus_pa),
            "poisson_ratio": float(self.poisson_ratio),
            # No tensile strength beyond cohesion, no compressive cap: a granular material.
            "tensile_yield_ratio": 0.0,
            "yield_pressure": 1.0e12,
            "viscosity": float(self.viscosity_pa_s),
            "dilatancy": float(self.dilatancy),
            "hardening": float(self.hardening),
        }

    def with_repose(self, repose_angle_deg: float, *,
                    spacing_m: float = CALIBRATION_SPACING_M) -> MpmMaterial:
        """This material calibrated to ``repose_angle_deg`` at particle spacing ``spacing_m`` [m]."""
        mu = friction_for_repose(repose_angle_deg, cohesion_pa=self.cohesion_pa, spacing_m=spacing_m)
        return replace(self, repose_angle_deg=repose_angle_deg, friction=mu)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _preset(name, bulk_density, packing, repose, cohesion=0.0, bucket_friction=0.4):
    return MpmMaterial(name, bulk_density, packing, repose, friction_for_repose(repose, cohesion_pa=cohesion),
                       cohesion,
                       bucket_friction=bucket_friction)


# The MinSlope materials (wam.datagen.minslope.materials.MATERIALS), same names, densities, cohesion
# and repose angles; the friction comes from the calibration table of the material's cohesion.
# Packing 0.60 (physics.md).
def _from_minslope() -> dict[str, MpmMaterial]:
    from wam.datagen.minslope.materials import MATERIALS

    return {name: _preset(name, m.bulk_density_kg_m3, 0.60, m.repose_angle_deg, m.cohesion_pa)
            for name, m in MATERIALS.items()}


MPM_PRESETS: dict[str, MpmMaterial] = _from_minslope()


def mpm_material(material: Any, *, repose_angle_deg: float | None = None,
                 spacing_m: float | None = None) -> MpmMaterial:
    """An :class:`MpmMaterial` from a preset name, an ``MpmMaterial``, or any wam material object.

    With ``spacing_m`` [m], a preset or wam material takes the friction calibrated at that particle
    spacing (:data:`REPOSE_CALIBRATION_BY_SPACING`; the presets' own frictions are the 0.2 m ones); an
    ``MpmMaterial`` keeps its friction unless ``repose_angle_deg`` is given. A wam material
    (MinSlope's ``MATERIALS`` entries) is read by attribute: bulk density, repose angle (falling back
    to the internal friction angle), cohesion, packing fraction.
    """
    if isinstance(material, MpmMaterial):
        out = material
    elif isinstance(material, str):
        if material not in MPM_PRESETS:
            raise InputError(f"unknown MPM material {material!r}; presets: {', '.join(MPM_PRESETS)}")
        out = MPM_PRESETS[material]
    else:
        def pick(*names, default=None):
            for n in names:
                v = material.get(n) if isinstance(material, dict) else getattr(material, n, None)
                if v is not None:
                    return float(v)
            return default

        name = material.get("name") if isinstance(material, dict) else getattr(material, "name", None)
        name = name or "custom"
        density = pick("bulk_density_kg_m3", "density_kg_m3", "bulk_density", "density")
        repose = pick("repose_angle_deg", "angle_of_repose_deg")
        if repose is None:
            rad = pick("repose_angle_rad", "friction_angle_rad", "internal_friction_rad")
            repose = math.degrees(rad) if rad is not None else pick("friction_angle_deg")
        if density is None or repose is None:
            raise InputError(f"material {name!r}: needs a bulk density and a repose (or friction) angle")
        cohesion = pick("cohesion_pa", "cohesion", default=0.0)
        packing = pick("packing_fraction", default=0.6)
        out = MpmMaterial(str(name), density, packing, repose,
                          friction_for_repose(repose, cohesion_pa=cohesion), cohesion)
    if repose_angle_deg is not None or (spacing_m is not None and not isinstance(material, MpmMaterial)):
        out = out.with_repose(out.repose_angle_deg if repose_angle_deg is None else repose_angle_deg,
                              spacing_m=CALIBRATION_SPACING_M if spacing_m is None else spacing_m)
    return out
