"""pybullet granular domain: rigid spheres on MinSlope pile sections, scooped by wam's bucket, written as
Chrono output files (``wam generate chrono-style``). Importing this package does not import pybullet.
See docs/chrono.md.
"""

from __future__ import annotations

from .materials import PACKING_FRACTION, PYBULLET_PRESETS, REPOSE_CALIBRATION, SphereMaterial, sphere_material

__all__ = ["PACKING_FRACTION", "PYBULLET_PRESETS", "REPOSE_CALIBRATION", "SphereMaterial", "sphere_material"]
