"""One scoop in the MPM scene: drive the bucket along its trajectory, take the load out, settle.

For every environment at once (trajectories may differ in length):

1. the pre-scoop height map is the settled pile's bank-volume height (:func:`surface`: every
   particle's ``s^3`` shared among the cells under its ``s x s`` plan square, over the cell area);
2. the bucket follows its :class:`~wam.geometry.trajectory.BucketTrajectory` (approach, cut, curl,
   lift): each step writes the pose interpolated at the step's start and the velocity to the next
   step's pose, so the collider moves exactly along the path;
3. at the end of the lift the load is the set of particles inside the bucket (cavity plus the 2:1
   heap, :func:`wam.geometry.particles.loaded_mask`); its bulk volume is the particles' solid volume
   over the packing fraction (``count * s^3``); those particles leave the simulation and the bucket
   parks above the scene;
4. the pile settles (no bucket) and the post-scoop map is rasterised the same way; particles that
   fell through the ground plane are counted (``leaked_particles``) so the caller can drop the scoop.

The map and the load share one volume: ``s^3`` a particle, the packing of the lattice the pile
starts from. So a map's volume is ``count * s^3`` of the particles on it, and the drop of a scoop is
the load's volume wherever the cut material goes on the map; where the material stands looser than
the lattice (a spill, a loosened cut) the map reads the column it would make at the lattice's
packing, lower than its surface. The top surface (highest ``z + s/2`` a cell, what a scanner
sees) is not used: the bucket leaves the surface loose and rough, and on the bench cut of
``wam check physics`` at 0.2 m it drops by 0.59 of the 2.04 m^3 loaded (docs/physics.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wam.datagen.particle_piles import pose_at
from wam.geometry.bucket import BucketPose
from wam.geometry.grid import GridSpec, HeightGrid
from wam.geometry.particles import loaded_mask, loaded_volume_m3
from wam.geometry.raster import rasterize_mass
from wam.geometry.trajectory import BucketTrajectory

from .scene import MpmScene

__all__ = ["ScoopOutcome", "below_ground_mask", "run_scoops", "surface"]


def surface(scene: MpmScene, env: int, grid: GridSpec | HeightGrid) -> HeightGrid:
    """Bank-volume height map of one pile's active particles on ``grid`` (empty cells are ground) [m].

    Each particle is a cube of the lattice spacing s at the lattice's packing: its ``s^3`` is shared
    among the cells its ``s x s`` plan square overlaps, and a cell's height is its volume over its
    area (the material standing in columns on the ground), so the map holds ``count * s^3``.
    """
    s = scene.settings.spacing_m
    return rasterize_mass(scene.positions(env), GridSpec.of(grid), particle_volume_m3=s**3,
                          packing_fraction=1.0, footprint_m=s, empty_is_ground=True)


def _velocity(a: BucketPose, b: BucketPose, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear velocity of the lip and world angular velocity taking pose ``a`` to ``b`` in ``dt``."""
    from scipy.spatial.transform import Rotation

    lin = (b.lip_xyz - a.lip_xyz) / dt
    rel = Rotation.from_matrix(b.rotation() @ a.rotation().T)
    return lin, rel.as_rotvec() / dt


@dataclass
class ScoopOutcome:
    """What one scoop did to one pile.

    Attributes:
        pre, post: Top-surface height maps before and after (settled) [m].
        trajectory: The path the bucket followed.
        loaded_volume_m3: Bulk volume of the load at the end of the lift [m^3].
        removed_particles: Particles taken out with the load.
        active_before, active_after: Particles in the simulation before and after the scoop.
        mass_before_kg, mass_after_kg: Their total mass [kg].
        sim_time_s: Simulated time of the scoop, settling included [s].
        leaked_particles: Active particles more than one spacing below the ground plane after the
            settle: they fell through it, a solver failure that spoils ``post`` (see
            :func:`below_ground_mask`).
    """

    pre: HeightGrid
    post: HeightGrid
    trajectory: BucketTrajectory | None
    loaded_volume_m3: float
    removed_particles: int
    active_before: int
    active_after: int
    mass_before_kg: float
    mass_after_kg: float
    sim_time_s: float
    leaked_particles: int = 0


def below_ground_mask(scene: MpmScene, env: int) -> np.ndarray:
    """Mask over one pile's particle array: active particles deeper than one spacing below z = 0.

    The ground is a plane at z = 0 and particles rest on it at z of about half a spacing, so one
    this deep has passed through it. Seen once in 520 GPU scoops at 0.2 m (2026-12-14): a few
    particles of a thin layer beside the sweep fell through during the settle and reached z = -965 m;
    the top-surface raster then read their depth as the surface.
    """
    z = scene.positions(env, active_only=False)[:, 2]
    return scene.active_mask(env) & (z < -scene.settings.spacing_m)


def run_scoops(
    scene: MpmScene,
    trajectories: Sequence[BucketTrajectory | None],
    grids: Sequence[GridSpec | HeightGrid],
    *,
    settle_s: float | None = None,
    progress=None,
) -> list[ScoopOutcome]:
    """One scoop per environment (None: that pile only settles), all piles simulated together.

    ``grids`` are the height-map grids of the pre/post maps, one per environment. ``progress`` is
    called with the number of steps done after each step (a tqdm ``update``), or None.
    """
    if scene.bucket is None:
        raise ValueError("run_scoops needs a scene with a bucket")
    n = scene.env_count
    if len(trajectories) != n or len(grids) != n:
        raise ValueError(f"need one trajectory and one grid per environment ({n})")
    dt = scene.settings.dt_s
    t_start = scene.sim_time_s
    pre = [surface(scene, e, grids[e]) for e in range(n)]
    before = [int(scene.active_mask(e).sum()) for e in range(n)]
    mass_before = [scene.active_mass_kg(e) for e in range(n)]
    vol = [0.0] * n
    removed = [0] * n
    running = []
    for e, tr in enumerate(trajectories):
        if tr is None:
            continue
        tr.validate()
        running.append(e)
    scene.set_buckets({e: (pose_at(trajectories[e], trajectories[e].t_s[0]), None, None) for e in running})
    t_local = 0.0
    while running:
        poses = {}
        for e in running:
            tr = trajectories[e]
            t0 = tr.t_s[0] + t_local
            a, b = pose_at(tr, t0), pose_at(tr, t0 + dt)
            poses[e] = (a, *_velocity(a, b, dt))
        scene.set_buckets(poses)
        scene.step()
        t_local += dt
        if progress is not None:
            progress(1)
        for e in list(running):
            tr = trajectories[e]
            if tr.t_s[0] + t_local >= tr.t_s[-1] - 1e-9:
                end = pose_at(tr, tr.t_s[-1])
                scene.set_bucket(e, end)
                pts = scene.positions(e, active_only=False)
                act = scene.active_mask(e)
                inside = loaded_mask(pts, scene.bucket, end) & act
                s = scene.settings.spacing_m
                phi = scene.materials[e].packing_fraction
                vol[e] = loaded_volume_m3(pts[inside], s**3 * phi, scene.bucket, end, packing_fraction=phi) \
                    if inside.any() else 0.0
                removed[e] = scene.remove(e, np.flatnonzero(inside))
                scene.set_bucket(e, None)
                running.remove(e)
    scene.settle(max_time_s=settle_s)
    return [
        ScoopOutcome(
            pre=pre[e], post=surface(scene, e, grids[e]), trajectory=trajectories[e],
            loaded_volume_m3=float(vol[e]), removed_particles=removed[e], active_before=before[e],
            active_after=int(scene.active_mask(e).sum()), mass_before_kg=mass_before[e],
            mass_after_kg=scene.active_mass_kg(e), sim_time_s=scene.sim_time_s - t_start,
            leaked_particles=int(below_ground_mask(scene, e).sum()),
        )
        for e in range(n)
    ]
