"""Loaded volume from particles (what sits inside the bucket at the end of a scoop) and the height
map that shares its measure (the bank volume of spheres)."""

from __future__ import annotations

import numpy as np

from wam.errors import InputError
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import GridSpec, HeightGrid
from wam.geometry.raster import rasterize_mass

__all__ = ["bank_volume_map", "loaded_mask", "loaded_volume_m3"]


def bank_volume_map(points: np.ndarray, radii_m: np.ndarray | float, grid_spec: GridSpec | HeightGrid, *,
                    packing_fraction: float, empty_is_ground: bool = True) -> HeightGrid:
    """Bank-volume heights of spheres on a grid [m]; a cell no sphere reaches is ground (0), or NaN with
    ``empty_is_ground=False``.

    Each sphere stands for the cube it fills in a bed of ``packing_fraction``: its solid volume over
    the packing fraction, shared among the cells under that cube's plan square (side
    ``(V_solid / phi)^(1/3)``), a cell's height being its volume over its area. So the map holds the
    bulk volume :func:`loaded_volume_m3` gives a load, and a scoop's map drop is its loaded volume
    plus whatever left the grid, however the bed's packing changes (a loosened cut, a rough top).
    Spheres whose centre lies outside the grid are not on it.
    """
    pts = np.asarray(points, dtype=np.float64)
    r = np.broadcast_to(np.asarray(radii_m, dtype=np.float64), (len(pts),))
    if not 0 < packing_fraction <= 1:
        raise InputError(f"bank_volume_map: packing_fraction must be in (0, 1], got {packing_fraction}")
    solid = 4.0 / 3.0 * np.pi * r**3
    return rasterize_mass(pts, grid_spec, particle_volume_m3=solid, packing_fraction=packing_fraction,
                          footprint_m=np.cbrt(solid / packing_fraction), empty_is_ground=empty_is_ground)


def loaded_mask(points: np.ndarray, bucket: Bucket, pose: BucketPose) -> np.ndarray:
    """Particles whose centre lies inside the bucket interior including the 2:1 heap."""
    return bucket.contains(points, pose, include_heap=True)


def loaded_volume_m3(points: np.ndarray, particle_volume_m3: np.ndarray | float, bucket: Bucket,
                     pose: BucketPose, *, packing_fraction: float) -> float:
    """Bulk volume [m^3] of the particles inside the bucket (cavity plus 2:1 heap) at ``pose``.

    ``particle_volume_m3`` is the solid volume of each particle (scalar or ``(P,)``); the bulk volume
    is the solid volume over ``packing_fraction`` (physics.md: 0.55-0.64 for granular beds).
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise InputError(f"loaded_volume_m3: points must be finite with shape (P, 3), got {pts.shape}")
    if not 0 < packing_fraction <= 1:
        raise InputError(f"loaded_volume_m3: packing_fraction must be in (0, 1], got {packing_fraction}")
    vol = np.asarray(particle_volume_m3, dtype=np.float64)
    if vol.ndim and vol.shape != (len(pts),):
        raise InputError(
            f"loaded_volume_m3: particle_volume_m3 must be a scalar or ({len(pts)},), got {vol.shape}"
        )
    inside = loaded_mask(pts, bucket, pose)
    solid = float(vol[inside].sum()) if vol.ndim else float(vol) * int(inside.sum())
    return solid / packing_fraction
