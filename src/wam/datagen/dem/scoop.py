"""One scoop in the DEM scene, the MPM domain's protocol, every pile at once.

1. the pre-scoop map is the settled spheres' bank volume (:func:`surface`: each sphere's solid
   volume over the preset's packing fraction, spread over the plan square of the cube it fills at
   that packing; :func:`wam.geometry.particles.bank_volume_map`);
2. each bucket follows its :class:`~wam.geometry.trajectory.BucketTrajectory`: the poses at every
   step's start and the velocities to the next step's pose (lip velocity and angular velocity, so
   the contact sees ``v + omega x r``) are uploaded once, and the kernels run without a host round
   trip until the next pile's path ends;
3. at the end of a pile's lift the load is the set of spheres inside the bucket (cavity plus 2:1
   heap, :func:`wam.geometry.particles.loaded_mask`); its bulk volume is their solid volume over
   the packing fraction; they leave the simulation and that bucket parks;
4. the piles settle and the post-scoop map is rasterised the same way.

The map and the load share one measure, the bulk volume at the preset's packing fraction, so a
scoop's map drop is its loaded volume plus the spheres that left the section. The top surface
(:func:`particle_surface`, ``z + r``, what a scanner sees) is not the samples' map: the bucket
loosens the bed it cuts and the next scoop takes the loose material away, so the top surface's
drop is 0.4-1.2 of the load, scoop by scoop (``wam check physics``, docs/dem.md).

The draft force (the particles' force on the bucket, summed over contacts) is kept per step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from wam.datagen.particle_piles import pose_at
from wam.geometry.bucket import rotation_matrices
from wam.geometry.grid import GridSpec, HeightGrid
from wam.geometry.particles import bank_volume_map, loaded_mask, loaded_volume_m3
from wam.geometry.raster import rasterize_top_surface
from wam.geometry.trajectory import BucketTrajectory

from .scene import DemScene

__all__ = ["DemScoopOutcome", "particle_surface", "run_scoops", "schedule", "surface"]


def particle_surface(points: np.ndarray, radii: np.ndarray, grid: GridSpec | HeightGrid) -> HeightGrid:
    """Top-surface map of spheres on ``grid`` (empty cells are ground); spheres outside are ignored."""
    spec = GridSpec.of(grid)
    x1 = spec.x0_m + spec.nx * spec.resolution_m
    y1 = spec.y0_m + spec.ny * spec.resolution_m
    inside = ((points[:, 0] >= spec.x0_m) & (points[:, 0] < x1) & (points[:, 1] >= spec.y0_m)
              & (points[:, 1] < y1))
    return rasterize_top_surface(points[inside], radii[inside], spec, empty_is_ground=True)


def surface(scene: DemScene, env: int, grid: GridSpec | HeightGrid) -> HeightGrid:
    """Bank-volume height map of one pile's active spheres on ``grid`` (the samples' map) [m]."""
    return bank_volume_map(scene.positions(env), scene.radii(env), grid,
                           packing_fraction=scene.materials[env].packing_fraction)


def schedule(trajectory: BucketTrajectory, *, dt_s: float, steps: int) -> tuple[np.ndarray, ...]:
    """Poses ``(steps, 7)`` (lip xyz, quaternion xyzw) at each step's start and the lip and angular
    velocities ``(steps, 3)`` to the next step's pose; steps past the path's end hold NaN (parked)."""
    from scipy.spatial.transform import Rotation

    tr = trajectory
    n = min(steps, math.ceil((tr.t_s[-1] - tr.t_s[0]) / dt_s - 1e-9))
    t = tr.t_s[0] + np.arange(n + 1) * dt_s
    lip = np.stack([np.interp(t, tr.t_s, tr.lip_xyz[:, k]) for k in range(3)], axis=1)
    rot = rotation_matrices(np.interp(t, tr.t_s, np.unwrap(tr.heading_rad)),
                            np.interp(t, tr.t_s, tr.pitch_rad), np.interp(t, tr.t_s, tr.roll_rad))
    quat = Rotation.from_matrix(rot).as_quat()
    ang = Rotation.from_matrix(rot[1:] @ np.transpose(rot[:-1], (0, 2, 1))).as_rotvec() / dt_s
    poses = np.full((steps, 7), np.nan)
    lin = np.zeros((steps, 3))
    angular = np.zeros((steps, 3))
    poses[:n] = np.concatenate([lip[:n], quat[:n]], axis=1)
    lin[:n] = np.diff(lip, axis=0) / dt_s
    angular[:n] = ang
    return poses, lin, angular


@dataclass
class DemScoopOutcome:
    """What one scoop did to one pile.

    Attributes:
        pre, post: Bank-volume maps before and after (settled) [m].
        trajectory: The path the bucket followed.
        loaded_volume_m3: Bulk volume of the load at the end of the lift [m^3].
        removed_particles: Spheres taken out with the load.
        active_before, active_after: Spheres in the simulation before and after.
        sim_time_s: Simulated time of the scoop, settling included [s].
        draft_force_n: Force of the particles on the bucket at every step of its path, ``(S, 3)`` [N].
        dt_s: Time step [s].
        frames: Particle snapshots (positions) at ``"pre"``, ``"lift"`` (end of the lift, before the
            load leaves) and ``"post"``: what a USD stage of the scoop holds.
    """

    pre: HeightGrid
    post: HeightGrid
    trajectory: BucketTrajectory | None
    loaded_volume_m3: float
    removed_particles: int
    active_before: int
    active_after: int
    sim_time_s: float
    draft_force_n: np.ndarray
    dt_s: float
    frames: dict[str, np.ndarray] = field(default_factory=dict)

    def draft_summary(self) -> dict:
        """Peak and mean draft [N] over the path, and the path's draft every 0.1 s (x, y, z)."""
        f = self.draft_force_n
        if len(f) == 0:
            return {"peak_n": 0.0, "mean_n": [0.0, 0.0, 0.0], "series_dt_s": 0.1, "series_n": []}
        every = max(1, round(0.1 / self.dt_s))
        return {"peak_n": float(np.linalg.norm(f, axis=1).max()), "mean_n": f.mean(axis=0).round(3).tolist(),
                "series_dt_s": every * self.dt_s, "series_n": f[::every].round(1).tolist()}


def run_scoops(scene: DemScene, trajectories: Sequence[BucketTrajectory | None],
               grids: Sequence[GridSpec | HeightGrid], *, settle_s: float = 3.0,
               settle_speed_m_s: float = 0.05, keep_frames: bool = False,
               progress=None) -> list[DemScoopOutcome]:
    """One scoop per pile (None: that pile only settles), all piles simulated together."""
    if scene.bucket is None:
        raise ValueError("run_scoops needs a scene with a bucket")
    n = scene.env_count
    if len(trajectories) != n or len(grids) != n:
        raise ValueError(f"need one trajectory and one grid per pile ({n})")
    dt = scene.dt_s
    t_start = scene.sim_time_s
    pre = [surface(scene, e, grids[e]) for e in range(n)]
    frames: list[dict] = [{"pre": scene.positions(e, active_only=False)} if keep_frames else {}
                          for e in range(n)]
    before = [int(scene.active_mask(e).sum()) for e in range(n)]
    length = [0] * n
    for e, tr in enumerate(trajectories):
        if tr is not None:
            tr.validate()
            length[e] = math.ceil((tr.t_s[-1] - tr.t_s[0]) / dt - 1e-9)
    total = max(length)
    poses = np.full((max(total, 1), n, 7), np.nan)
    lin, ang = np.zeros((max(total, 1), n, 3)), np.zeros((max(total, 1), n, 3))
    for e, tr in enumerate(trajectories):
        if tr is not None:
            poses[:, e], lin[:, e], ang[:, e] = schedule(tr, dt_s=dt, steps=max(total, 1))
    scene.set_schedule(poses, lin, ang)
    vol, removed = [0.0] * n, [0] * n
    done = 0
    for end in sorted(set(length) - {0}):
        scene.step(end - done)
        if progress is not None:
            progress(end - done)
        done = end
        for e in (e for e in range(n) if length[e] == end):
            tr = trajectories[e]
            pose = pose_at(tr, tr.t_s[-1])
            pts = scene.positions(e, active_only=False)
            inside = loaded_mask(pts, scene.bucket, pose) & scene.active_mask(e)
            if keep_frames:
                frames[e]["lift"] = pts
            r = scene.radii(e, active_only=False)
            phi = scene.materials[e].packing_fraction
            vol[e] = loaded_volume_m3(pts[inside], 4.0 / 3.0 * math.pi * r[inside] ** 3, scene.bucket, pose,
                                      packing_fraction=phi) if inside.any() else 0.0
            removed[e] = scene.remove(e, np.flatnonzero(inside))
    draft = scene.draft_force_n()
    scene.settle(max_time_s=settle_s, speed_m_s=settle_speed_m_s)
    out = []
    for e in range(n):
        if keep_frames:
            frames[e]["post"] = scene.positions(e, active_only=False)
        out.append(DemScoopOutcome(
            pre=pre[e], post=surface(scene, e, grids[e]), trajectory=trajectories[e],
            loaded_volume_m3=float(vol[e]), removed_particles=removed[e], active_before=before[e],
            active_after=int(scene.active_mask(e).sum()), sim_time_s=scene.sim_time_s - t_start,
            draft_force_n=draft[:length[e], e], dt_s=dt, frames=frames[e]))
    return out
