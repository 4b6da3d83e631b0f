"""Episodes of the particle domains (MPM, DEM, pybullet): a working-face section of a MinSlope pile,
scoops chosen the MinSlope way, the bucket driven along the chosen trajectory.

The pile, its seeded surface roughness, its material and the initial face anchor come from
:class:`wam.datagen.minslope.env.MinSlopeEnv`, so a particle episode starts from the very terrain a
MinSlope episode of the same (pile, material, seed) starts from. A particle scene simulates only a
``section_m`` square around the anchor (the face side gets ``face_margin_m`` of open ground for the
bucket's approach); walls hold the cut sides. Actions are drawn like MinSlope's heuristic
(:func:`~wam.geometry.action.sample_near_anchor`), planned on the *current simulated surface* with
the shared :mod:`wam.geometry.scoop_path`, and the one whose swept volume is closest to 85 % of the
bucket's capacity is executed. Its path is the level crowd
(:data:`~wam.datagen.particle_paths.LEVEL_CROWD_STYLE`):
the same heading, offset, approach, cut length cap, speed and curl as every domain, but the bucket
crowds level into the face and curls once it is full (the surface-following cut fills a simulated
bucket to only 0.70, docs/mpm.md).

The episode plan (:func:`episode_specs`: pile geometries split-disjoint, materials in rotation) and the
trajectory helpers (:func:`trim_approach`, :func:`pose_at`, :data:`PARK_HEIGHT_M`) are shared too.
"""

from __future__ import annotations

import numpy as np

from wam.datagen.episodes import EpisodeSpec
from wam.datagen.minslope.env import MinSlopeEnv
from wam.datagen.minslope.materials import MATERIALS
from wam.datagen.minslope.piles import geometries
from wam.datagen.particle_paths import LEVEL_CROWD_STYLE, ParticlePathStyle, particle_scoop_path
from wam.geometry.action import sample_near_anchor
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.edge_strip import swept_volumes
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import ScoopPath, ScoopPathConfig, scoop_profiles
from wam.geometry.trajectory import PHASE_APPROACH, BucketTrajectory

__all__ = [
    "APPROACH_LEAD_S",
    "PARK_HEIGHT_M",
    "choose_action",
    "episode_specs",
    "pile_section",
    "pose_at",
    "trim_approach",
]

# Simulated time kept before the bucket reaches the face: earlier approach frames are in free air.
APPROACH_LEAD_S = 0.6
# Where an idle bucket waits: far above any pile, so it never meets a particle.
PARK_HEIGHT_M = 40.0
_SPLIT_OF_INDEX = ("train", "train", "train", "val", "test")


def episode_specs(n: int, *, seed: int) -> list[EpisodeSpec]:
    """``n`` episodes: pile geometries of their split, materials in rotation, seeds from ``seed``."""
    mats = list(MATERIALS.values())
    out = []
    counters = {"train": 0, "val": 0, "test": 0}
    for i in range(n):
        split = _SPLIT_OF_INDEX[i % 5]
        geoms = geometries(split)
        k = counters[split]
        counters[split] += 1
        mat = mats[(i + i // 5) % len(mats)]
        out.append(EpisodeSpec(i, split, geoms[k % len(geoms)], mat, seed * 100_003 + i))
    return out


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
                  style: ParticlePathStyle = LEVEL_CROWD_STYLE) -> tuple[np.ndarray, ScoopPath]:
    """A productive action on ``terrain``: of ``candidates`` near the anchor, the one whose swept
    volume (shared surface-following path) is closest to ``target_fill`` of the capacity with its
    cut inside the section; its path is ``style``'s (:mod:`wam.datagen.particle_paths`)."""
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
    return a[k], particle_scoop_path(terrain, a[k], anchor_xy=np.asarray(anchor_xy, float), bucket=bucket,
                                style=style)


def trim_approach(trajectory: BucketTrajectory, *, lead_s: float = APPROACH_LEAD_S) -> BucketTrajectory:
    """The trajectory from ``lead_s`` before the cut starts (the bucket is in the air before)."""
    approach = np.flatnonzero(trajectory.phase == PHASE_APPROACH)
    if len(approach) == 0:
        return trajectory
    t_cut = trajectory.t_s[approach[-1]]
    t0 = max(trajectory.t_s[0], t_cut - lead_s)
    keep = trajectory.t_s >= t0
    return BucketTrajectory(trajectory.t_s[keep], trajectory.lip_xyz[keep], trajectory.heading_rad[keep],
                            trajectory.pitch_rad[keep], trajectory.roll_rad[keep], trajectory.phase[keep],
                            source=trajectory.source)


def pose_at(trajectory: BucketTrajectory, t_s: float) -> BucketPose:
    """The bucket pose linearly interpolated at time ``t_s`` (clamped to the trajectory's span)."""
    t = trajectory.t_s
    lip = np.array([np.interp(t_s, t, trajectory.lip_xyz[:, k]) for k in range(3)])
    heading = np.interp(t_s, t, np.unwrap(trajectory.heading_rad))
    pitch = np.interp(t_s, t, trajectory.pitch_rad)
    return BucketPose(lip, heading, pitch, np.interp(t_s, t, trajectory.roll_rad))
