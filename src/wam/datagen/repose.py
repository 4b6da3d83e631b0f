"""Repose-angle measurement shared by the particle domains: the steep start cone, the settled flank angle.

The top surface of a settled cone is the highest particle top (z + s/2) in each ``spacing`` cell; the
flank angle is the least-squares slope of top height against distance from the pile axis over the
cells between 20 % and 80 % of the settled peak height (the rounded crest and the toe are left out).
"""

from __future__ import annotations

import math

import numpy as np

from wam.geometry.grid import HeightGrid

__all__ = ["cone_terrain", "flank_angle_deg"]


def cone_terrain(*, height_m: float, flank_deg: float = 60.0, resolution_m: float = 0.1,
                 margin_m: float = 3.0) -> HeightGrid:
    """A cone of ``height_m`` with flank angle ``flank_deg``, centred in a grid at the origin."""
    radius = height_m / math.tan(math.radians(flank_deg))
    half = radius + margin_m + height_m  # room for the slumped toe
    n = int(np.ceil(2 * half / resolution_m))
    xs = -half + (np.arange(n) + 0.5) * resolution_m
    r = np.hypot(*np.meshgrid(xs, xs, indexing="ij"))
    z = np.clip(height_m - r * math.tan(math.radians(flank_deg)), 0.0, None)
    return HeightGrid(z, -half, -half, resolution_m)


def flank_angle_deg(points: np.ndarray, *, spacing_m: float, low: float = 0.2, high: float = 0.8) -> float:
    """Flank angle [deg] of a conical pile of particles, fitted on its top surface (see module doc)."""
    pts = np.asarray(points, float)
    centre = pts[:, :2].mean(axis=0)
    ij = np.floor((pts[:, :2] - centre) / spacing_m).astype(np.int64)
    keys, inv = np.unique(ij, axis=0, return_inverse=True)
    top = np.full(len(keys), -np.inf)
    np.maximum.at(top, inv.ravel(), pts[:, 2] + 0.5 * spacing_m)
    r = np.hypot(*((keys + 0.5) * spacing_m).T)
    peak = top.max()
    sel = (top >= low * peak) & (top <= high * peak)
    if sel.sum() < 5:
        return float("nan")
    slope, _ = np.polyfit(r[sel], top[sel], 1)
    return float(math.degrees(math.atan(-slope)))
