"""One pybullet episode: scoops on a sphere bed of a MinSlope pile section, written as Chrono output.

The section, its material and the scoops are those of every particle domain
(:mod:`wam.datagen.particle_piles`: the MinSlope pile and anchor, the working-face section, actions drawn
near the anchor and planned on the current surface with the shared scoop path, the level-crowd path).
Per scoop:

1. the bucket stands parked above the section while the bed settles; frames are written every
   ``frame_dt_s`` throughout (``step%06d.<ext>`` particles, ``step%06d_mesh.vtk`` the bucket mesh in
   the world, one row of the ``tool_pose.csv`` ChWriterCSV log);
2. the bucket is put at the path's first pose and follows it, its pose and velocity set every step;
3. at the end of the lift the frame with the load in the bucket is written, then the load is emptied
   (those spheres leave the scene) and the bucket parks again;
4. the bed settles with the bucket parked: the standing spell the converter reads as "after".

The converter (:mod:`wam.adapters.chrono`) finds the scoops again from the tool motion alone.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from wam.adapters.chrono.formats import write_particle_frame, write_pose_log, write_vtk_mesh
from wam.datagen.episodes import EpisodeSpec
from wam.datagen.particle_piles import choose_action, pile_section, pose_at, trim_approach
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import HeightGrid
from wam.geometry.particles import loaded_mask
from wam.geometry.raster import rasterize_top_surface

from .materials import PACKING_FRACTION, SOLVER_ITERATIONS, sphere_material
from .scene import SphereScene, quaternion_wxyz

__all__ = ["SUFFIX", "SimConfig", "active_region", "simulate_episode"]

SUFFIX = {"gpu-csv": ".csv", "gpu-hdf5": ".h5", "deme-csv": ".csv"}


@dataclass(frozen=True)
class SimConfig:
    """Settings of the pybullet domain (SI)."""

    radius_m: float = 0.18
    spread: float = 0.1  # radii uniform in radius_m * (1 +- spread); 0 for Chrono::GPU's one radius
    section_m: float = 10.0
    dt_s: float = 1.0 / 60.0
    frame_dt_s: float = 0.1
    solver_iterations: int = SOLVER_ITERATIONS  # the calibration's: its cones come to rest
    settle_max_s: float = 3.0
    settle_speed_m_s: float = 0.1
    dwell_s: float = 0.6  # standing spell written before every scoop (the profile's dwell_s is 0.5)
    approach_lead_s: float = 1.0  # simulated time kept before the lip reaches the face
    # A scoop simulates the spheres within this distance of the ground the bucket's body passes over
    # and above this depth under its lowest point; the rest of the bed holds still (see active_region).
    # None simulates every sphere.
    active_margin_m: float | None = 1.5
    active_depth_m: float = 1.0

    @property
    def substeps(self) -> int:
        return max(1, round(self.frame_dt_s / self.dt_s))


class _Recorder:
    """Writes one frame (particles in each format, tool mesh, pose-log row) into each run folder."""

    def __init__(self, scene: SphereScene, folders: dict[str, Path], frame_dt_s: float):
        self.scene, self.folders, self.frame_dt_s = scene, folders, frame_dt_s
        self.frame = 0
        self.rows: list[list[float]] = []

    def __call__(self) -> None:
        sc = self.scene
        pts, vel = sc.positions(), sc.velocities()
        pose = sc.pose
        verts = pose.to_world(sc.mesh_vertices)
        for fmt, folder in self.folders.items():
            write_particle_frame(folder / f"step{self.frame:06d}{SUFFIX[fmt]}", fmt, pts, sc.radii, vel)
            write_vtk_mesh(folder / f"step{self.frame:06d}_mesh.vtk", verts, sc.mesh_faces)
        self.rows.append([self.frame * self.frame_dt_s, *np.asarray(pose.lip_xyz, float),
                          *quaternion_wxyz(pose.rotation())])
        self.frame += 1

    def close(self) -> None:
        for folder in self.folders.values():
            write_pose_log(folder / "tool_pose.csv", np.array(self.rows))


def _surface(scene: SphereScene, grid: HeightGrid) -> HeightGrid:
    return rasterize_top_surface(scene.positions(), scene.radii, grid, empty_is_ground=True)


def _hold(scene: SphereScene, rec: _Recorder, seconds: float, substeps: int) -> None:
    for _ in range(max(1, math.ceil(seconds / (substeps * scene.dt_s) - 1e-9))):
        scene.step(substeps)
        rec()


def active_region(centres: np.ndarray, poses: BucketPose, bucket: Bucket, *, margin_m: float,
                  depth_m: float, spacing_m: float = 0.25) -> np.ndarray:
    """Which spheres (centres ``(N, 3)``) a scoop along ``poses`` can move: a mask ``(N,)``.

    A sphere is in when its centre lies within ``margin_m`` (horizontally) of the ground the bucket's
    body passes over and no deeper than ``depth_m`` under the lowest point the bucket reaches. The
    body is the box of the bucket's outer hull, filled with points ``spacing_m`` apart.
    """
    from scipy.spatial import cKDTree

    hull = bucket.hull_vertices_bucket
    axes = [np.arange(lo, hi + spacing_m, spacing_m) for lo, hi in zip(hull.min(0), hull.max(0), strict=True)]
    box = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    body = poses.to_world(box).reshape(-1, 3)
    c = np.asarray(centres, float)
    near = cKDTree(body[:, :2]).query(c[:, :2], distance_upper_bound=margin_m + spacing_m)[0] < np.inf
    return near & (c[:, 2] >= body[:, 2].min() - depth_m)


def _velocity(a: BucketPose, b: BucketPose, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.spatial.transform import Rotation

    rel = Rotation.from_matrix(b.rotation() @ a.rotation().T)
    return (b.lip_xyz - a.lip_xyz) / dt, rel.as_rotvec() / dt


def simulate_episode(spec: EpisodeSpec, *, scoops: int, config: SimConfig, folders: dict[str, Path],
                     bucket: Bucket) -> dict:
    """Simulate ``scoops`` scoops of ``spec`` and write the frames into ``folders`` (format -> folder).

    Writes ``episode.json`` (split, context, actions, what the simulator measured) into every folder and
    returns its content.
    """
    cfg = config
    terrain, anchor = pile_section(spec, section_m=cfg.section_m, bucket=bucket)
    mat = sphere_material(spec.material)
    scene = SphereScene(terrain, material=mat, radius_m=cfg.radius_m, spread=cfg.spread, dt_s=cfg.dt_s,
                        bucket=bucket, seed=spec.seed, solver_iterations=cfg.solver_iterations)
    rng = np.random.default_rng([spec.seed, spec.episode])
    for f in folders.values():
        f.mkdir(parents=True, exist_ok=True)
    rec = _Recorder(scene, folders, cfg.frame_dt_s)
    n = cfg.substeps
    dt = cfg.dt_s
    actions, loads, removed, simulated = [], [], [], []
    try:
        scene.step(round(0.5 / dt))
        scene.settle(max_time_s=cfg.settle_max_s, speed_m_s=cfg.settle_speed_m_s)
        start_spheres = len(scene.ids)
        for _ in range(scoops):
            action, path = choose_action(_surface(scene, terrain), anchor, rng, bucket=bucket)
            # The bucket is put on its path in the air, approach_lead_s before the cut; the approach
            # before that is free air and is not simulated (nor written: the first moving frame, and
            # the converter's ROI frame with it, is at that pose).
            traj = path.trajectory
            approach = np.flatnonzero(traj.phase == 0)
            t_cut = traj.t_s[approach[-1]] if approach.size else traj.t_s[0]
            t1 = traj.t_s[-1]
            t = max(traj.t_s[0], t_cut - cfg.approach_lead_s)
            if cfg.active_margin_m is not None:
                moved = trim_approach(traj, lead_s=cfg.approach_lead_s).resampled().poses()
                scene.set_active(active_region(scene.positions(), moved, bucket,
                                               margin_m=cfg.active_margin_m, depth_m=cfg.active_depth_m))
            simulated.append(int(scene.active.sum()))
            _hold(scene, rec, cfg.dwell_s, n)
            frames = max(1, math.ceil((t1 - t) / (n * dt) - 1e-9))
            scene.set_bucket(pose_at(traj, t))
            rec()
            for _ in range(frames):
                for _ in range(n):
                    a, b = pose_at(traj, t), pose_at(traj, t + dt)
                    lin, ang = _velocity(a, b, dt)
                    scene.set_bucket(a, velocity_m_s=lin, angular_rad_s=ang)
                    scene.step()
                    t += dt
                scene.set_bucket(pose_at(traj, t))  # clamped: the last frame is the end of the lift
                rec()
            inside = np.flatnonzero(loaded_mask(scene.positions(), bucket, scene.pose))
            solid = float((4.0 / 3.0 * np.pi * scene.radii[inside] ** 3).sum())
            loads.append(solid / PACKING_FRACTION)
            removed.append(scene.remove(inside))
            actions.append(np.asarray(action, float).tolist())
            scene.park_bucket()
            scene.settle(max_time_s=cfg.settle_max_s, speed_m_s=cfg.settle_speed_m_s,
                         check_every=n, on_check=rec)
            if path.face_found:
                anchor = path.b_xy.copy()
        _hold(scene, rec, cfg.dwell_s, n)
        rec.close()
    finally:
        scene.close()
    meta = {
        "episode": int(spec.episode), "split": spec.split, "context": spec.context(), "actions": actions,
        "simulator": {"name": "pybullet", "material": mat.to_dict(), "config": asdict(cfg),
                      "spheres": int(start_spheres), "frames": rec.frame, "loaded_m3": loads,
                      "removed_spheres": removed, "simulated_spheres": simulated,
                      "simulated_time_s": scene.time_s},
    }
    for f in folders.values():
        (f / "episode.json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta
