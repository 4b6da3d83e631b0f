"""Particle-domain variants of the shared scoop path (MPM, DEM, pybullet).

The shared generator (:mod:`wam.geometry.scoop_path`, owned by MinSlope) drives the lip along the
pre-scoop surface at the cutting depth. For the particle domains two variants can be tried without
changing that generator's behaviour for MinSlope:

* ``curl_time_s`` / ``cut_speed_m_s``: the generator's own constants, passed through a
  :class:`~wam.geometry.scoop_path.ScoopPathConfig` copy;
* ``crowd_angle_deg``: a *crowd* path: from the cutting start ``b`` the lip rises at a fixed
  shallow angle (drives into the face nearly horizontally, like a loader crowding a stockpile)
  instead of following the surface, never above the surface-following profile, and the cut stops
  (the curl begins) once the material above the lip over the inner width reaches
  ``crowd_fill_target`` of the heaped capacity.

:func:`particle_scoop_path` returns a :class:`~wam.geometry.scoop_path.ScoopPath` like ``scoop_path``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import (
    DEFAULT_CONFIG,
    ScoopPath,
    ScoopPathConfig,
    path_from_profiles,
    scoop_profiles,
)

__all__ = ["LEVEL_CROWD_STYLE", "SURFACE_STYLE", "ParticlePathStyle", "particle_scoop_path"]


@dataclass(frozen=True)
class ParticlePathStyle:
    """How a particle domain turns an action into a bucket path.

    Attributes:
        curl_time_s: Duration of the curl [s] (None: the shared generator's 1.5 s).
        cut_speed_m_s: Nominal crowd speed through the pile [m/s] (None: the shared 1.0 m/s).
        crowd_angle_deg: None follows the surface at the cutting depth (the shared path); a value
            drives the lip in from ``b`` rising at this angle [deg], capped by the surface profile.
        crowd_fill_target: With a crowd angle, the cut ends where the material above the lip over
            the bucket's inner width reaches this fraction of the heaped capacity [-].
    """

    curl_time_s: float | None = None
    cut_speed_m_s: float | None = None
    crowd_angle_deg: float | None = None
    crowd_fill_target: float = 1.1

    def config(self, base: ScoopPathConfig = DEFAULT_CONFIG) -> ScoopPathConfig:
        changes = {}
        if self.curl_time_s is not None:
            changes["curl_time_s"] = float(self.curl_time_s)
        if self.cut_speed_m_s is not None:
            changes["cut_speed_m_s"] = float(self.cut_speed_m_s)
        return replace(base, **changes) if changes else base


# The shared generator's path, unchanged.
SURFACE_STYLE = ParticlePathStyle()
# The particle domains' default: crowd in level from b, curl at 1.3 x the heaped capacity above the lip
# (docs/mpm.md, "Bucket fill": the full dry-sand face loads 1.00 of capacity instead of 0.70).
LEVEL_CROWD_STYLE = ParticlePathStyle(crowd_angle_deg=0.0, crowd_fill_target=1.3)


def _surface_along(terrain: HeightGrid, xy: np.ndarray) -> np.ndarray:
    i, j = terrain.index_of(xy[:, 0], xy[:, 1])
    nx, ny = terrain.shape
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    z = np.nan_to_num(np.asarray(terrain.z, float))[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)]
    return np.where(inside, z, 0.0)


def _crowd(profiles, terrain: HeightGrid, *, style: ParticlePathStyle, bucket: Bucket):
    """Row 0 of ``profiles`` with a crowd edge profile and the cut cut short at the fill target."""
    na, nc = int(profiles.n_approach[0]), int(profiles.n_cut[0])
    nf = na + nc + 1
    s = profiles.s_m[0, :nf]
    u = np.array([math.cos(profiles.physical[0, 0]), math.sin(profiles.physical[0, 0])])
    xy = profiles.b_xy[0][None, :] + s[:, None] * u[None, :]
    follow = profiles.edge_z_m[0, :nf]
    z_b = follow[na]
    rise = z_b + np.maximum(s, 0.0) * math.tan(math.radians(style.crowd_angle_deg))
    edge = np.where(s > 0.0, np.minimum(follow, rise), follow)
    edge = np.maximum(edge, 0.0)
    # Material above the lip, accumulated along the cut (a prism of the bucket's inner width).
    above = np.clip(_surface_along(terrain, xy) - edge, 0.0, None)
    ds = np.diff(s, prepend=s[0])
    volume = np.cumsum(np.where(s > 0.0, above * ds, 0.0)) * bucket.width_m
    full = np.flatnonzero(volume >= style.crowd_fill_target * bucket.heaped_capacity_m3)
    end = int(full[0]) if len(full) else nf - 1
    end = max(end, na + 1)
    out = replace(profiles, edge_z_m=profiles.edge_z_m.copy(), n_cut=profiles.n_cut.copy(),
                  c_xy=profiles.c_xy.copy())
    out.edge_z_m[0, :nf] = edge
    out.n_cut[0] = end - na
    out.c_xy[0] = xy[end]
    return out


def particle_scoop_path(terrain: HeightGrid, action: np.ndarray, *, anchor_xy: np.ndarray,
                   bucket: Bucket = DEFAULT_BUCKET, style: ParticlePathStyle = SURFACE_STYLE,
                   config: ScoopPathConfig = DEFAULT_CONFIG) -> ScoopPath:
    """The particle path of one normalized action (``style`` = :data:`SURFACE_STYLE`: the shared one)."""
    cfg = style.config(config)
    prof = scoop_profiles(terrain, np.asarray(action, float), np.asarray(anchor_xy, float), config=cfg)
    if style.crowd_angle_deg is not None:
        prof = _crowd(prof, terrain, style=style, bucket=bucket)
    return path_from_profiles(prof, 0, config=cfg)
