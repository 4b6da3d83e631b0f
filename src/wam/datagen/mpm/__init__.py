"""Newton implicit-MPM domain: granular scoops on pile sections, calibrated materials, ``wam generate mpm``.

Importing this package does not import Newton or Warp; the submodules that simulate do, on use.
See docs/mpm.md.
"""

from __future__ import annotations

from .materials import (
    MPM_PRESETS,
    REPOSE_CALIBRATION,
    REPOSE_CALIBRATION_BY_COHESION,
    MpmMaterial,
    mpm_material,
)
from .settings import COARSE, FINE, REFERENCE, SolverSettings

__all__ = [
    "COARSE",
    "FINE",
    "MPM_PRESETS",
    "REFERENCE",
    "REPOSE_CALIBRATION",
    "REPOSE_CALIBRATION_BY_COHESION",
    "MpmMaterial",
    "SolverSettings",
    "mpm_material",
]
