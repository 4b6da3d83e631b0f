"""MPM episodes: a working-face section of a MinSlope pile, scoops chosen the MinSlope way.

The pile, its seeded surface roughness, its material and the initial face anchor come from
:class:`wam.datagen.minslope.env.MinSlopeEnv`, so an MPM episode starts from the very terrain a
MinSlope episode of the same (pile, material, seed) starts from. The MPM scene simulates only a
``section_m`` square around the anchor (the face side gets ``face_margin_m`` of open ground for the
bucket's approach); walls hold the cut sides. Actions are drawn like MinSlope's heuristic
(:func:`~wam.geometry.action.sample_near_anchor`), planned on the *current MPM surface* with
the shared :mod:`wam.geometry.scoop_path`, and the one whose swept volume is closest to 85 % of the
bucket's capacity is executed. Its path is the MPM domain's (:data:`~wam.datagen.mpm.paths.MPM_PATH_STYLE`):
the same heading, offset, approach, cut length cap, speed and curl as every domain, but the bucket
crowds level into the face and curls once it is full (the surface-following cut fills a simulated
bucket to only 0.70, docs/mpm.md).
"""

from __future__ import annotations

import numpy as np

from wam.datagen.episodes import EpisodeSpec
from wam.datagen.minslope.env import MinSlopeEnv
from wam.geometry.action import sample_near_anchor
from wam.geometry.bucket import Bucket
from wam.geometry.edge_strip import swept_volumes
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import ScoopPath, ScoopPathConfig, scoop_profiles

from .paths import MPM_PATH_STYLE, MpmPathStyle, mpm_scoop_path

__all__ = ["choose_action", "pile_section"]


def pile_section(spec: EpisodeSpec, *, section_m: float = 12.0, face_margin_m: float = 4.0,
                 bucket: Bucket | None = None) -> tuple[HeightGrid, np.ndarray]:
    """The initial terrain of the episode's working-face section and the face anchor (world, m).

    MinSlope's anchor is the mass-weighted centre of the fullest bucket-wide band, well inside the
    pile, while the loader comes from +x. So the section is placed on the face toe: the first cell
    beyond the anchor (+x, along the anchor's band) lower than the height at which the shared path
    generator finds the face (``ScoopPathConfig.face_threshold_m``). It
    spans ``[toe - section_m + face_margin_m, toe + face_margin_m]`` in x, so its +x side is open
    ground for the approach and its other sides cut the pile (walls hold them), and ``ay +- section_m / 2``
    in y, on the MinSlope 0.2 m cells.
    """
    env = MinSlopeEnv(spec.pile, spec.material, seed=spec.seed, bucket=bucket, max_scoops=1)
    terrain = env.terrain
    anchor = env.anchor_xy.copy()
    res = terrain.resolution_m
    nx, ny = terrain.shape
    n = round(section_m / res)
    half_band = max(1, round(0.5 * env.bucket.outer_width_m / res))
    ja = int(np.clip(np.floor((anchor[1] - terrain.y0_m) / res), 0, ny - 1))
    band = terrain.z[:, max(ja - half_band, 0):ja + half_band + 1].max(axis=1)
    ia = int(np.clip(np.floor((anchor[0] - terrain.x0_m) / res), 0, nx - 1))
    low = np.flatnonzero(band[ia:] < ScoopPathConfig().face_threshold_m)
    toe_x = terrain.x0_m + (ia + (low[0] if low.size else nx - 1 - ia)) * res
    i0 = int(np.floor((toe_x + face_margin_m - section_m - terrain.x0_m) / res))
    j0 = int(np.floor((anchor[1] - 0.5 * section_m - terrain.y0_m) / res))
    i0, j0 = min(max(i0, 0), nx - n), min(max(j0, 0), ny - n)
    z = terrain.z[i0:i0 + n, j0:j0 + n].copy()
    return HeightGrid(z, terrain.x0_m + i0 * res, terrain.y0_m + j0 * res, res), anchor


def choose_action(terrain: HeightGrid, anchor_xy: np.ndarray, rng: np.random.Generator, *, bucket: Bucket,
                  candidates: int = 16, target_fill: float = 0.85,
                  style: MpmPathStyle = MPM_PATH_STYLE) -> tuple[np.ndarray, ScoopPath]:
    """A productive action on ``terrain``: of ``candidates`` near the anchor, the one whose swept
    volume (shared surface-following path) is closest to ``target_fill`` of the capacity with its
    cut inside the section; its path is the MPM domain's (``style``, :mod:`wam.datagen.mpm.paths`)."""
    a = sample_near_anchor(rng, candidates)
    prof = scoop_profiles(terrain, a, np.asarray(anchor_xy, float))
    g = swept_volumes(terrain, prof, bucket=bucket)
    nx, ny = terrain.shape
    x0, y0 = terrain.x0_m, terrain.y0_m
    x1, y1 = x0 + nx * terrain.resolution_m, y0 + ny * terrain.resolution_m
    pts = np.stack([prof.b_xy, prof.c_xy], axis=1)
    margin = 0.5 * bucket.outer_width_m
    inside = np.all((pts[..., 0] > x0 + 0.5) & (pts[..., 0] < x1) & (pts[..., 1] > y0 + margin)
                    & (pts[..., 1] < y1 - margin), axis=1)
    score = np.abs(g - target_fill * bucket.heaped_capacity_m3)
    score = np.where(inside, score, np.inf) if inside.any() else -g
    k = int(np.argmin(score))
    return a[k], mpm_scoop_path(terrain, a[k], anchor_xy=np.asarray(anchor_xy, float), bucket=bucket,
                                style=style)
