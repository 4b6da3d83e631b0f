"""Warp DEM domain: spheres on pile sections, a kinematic bucket mesh, ``wam generate dem``.

Importing this package does not import Warp; the submodules that simulate do, on use.
See docs/dem.md.
"""

from __future__ import annotations

from .materials import DEM_PRESETS, DemMaterial, dem_material

__all__ = ["DEM_PRESETS", "DemMaterial", "dem_material"]
