"""A Warp DEM scene: ``E`` granular piles of spheres, ground plane, section walls, kinematic buckets.

Piles sit side by side on a square layout of ``env_stride_m`` in one set of Warp arrays, so one
kernel launch advances every pile (GPU throughput); each pile keeps its own world frame (its height
map's coordinates) in this API. Particles fill the terrain volume on a face-centred cubic lattice
whose nearest-neighbour distance gives the material's packing fraction for the mean sphere, with
radii drawn uniformly within ``+-radius_spread`` of the mean; NaN cells hold no material.

Neighbours come from a ``wp.HashGrid`` rebuilt every ``rebuild_every`` steps; its query radius
carries a skin of half the mean radius, more than any particle moves between rebuilds. The bucket is
one ``wp.Mesh`` of :meth:`wam.geometry.bucket.Bucket.mesh` in the bucket frame, shared by every pile;
each pile's pose and velocity per step come from a schedule uploaded once per scoop (no host round
trip per step). Removed particles (a load) keep their slot with ``active = 0``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam.datagen.particle_piles import PARK_HEIGHT_M
from wam.datagen.warp_env import init_warp
from wam.errors import InputError, StoreError
from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid

from .materials import DemMaterial

__all__ = ["RADIUS_SPREAD", "DemScene", "fcc_particles", "section_walls"]

RADIUS_SPREAD = 0.15  # radii uniform in mean * (1 +- this)
WALL_HEIGHT_ABOVE_EDGE_M = 1.0


def fcc_particles(terrain: HeightGrid, *, distance_m: float) -> np.ndarray:
    """Face-centred cubic lattice points under ``terrain`` (nearest neighbours ``distance_m`` apart).

    Four cubic sub-lattices of edge ``a = distance_m * sqrt(2)``, shifted by half an edge; a point
    is kept when it lies under the height of the cell it falls in (lowest layer at ``a / 2``).
    """
    a = distance_m * math.sqrt(2.0)
    z = np.nan_to_num(np.asarray(terrain.z, float))
    nx, ny = z.shape
    ext_x, ext_y = nx * terrain.resolution_m, ny * terrain.resolution_m
    out = []
    for ox, oy, oz in ((0, 0, 0), (0.5, 0.5, 0), (0.5, 0, 0.5), (0, 0.5, 0.5)):
        xs = terrain.x0_m + (np.arange(int(np.floor(ext_x / a - ox))) + 0.5 + ox) * a
        ys = terrain.y0_m + (np.arange(int(np.floor(ext_y / a - oy))) + 0.5 + oy) * a
        gx, gy = np.meshgrid(xs, ys, indexing="ij")
        i, j = terrain.index_of(gx, gy)
        h = z[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)].ravel()
        count = np.maximum(np.floor(h / a - 0.5 - oz + 1.0), 0).astype(np.int64)  # (k + 0.5 + oz) a < h
        starts = np.cumsum(count) - count
        k = np.arange(int(count.sum())) - np.repeat(starts, count)
        out.append(np.stack([np.repeat(gx.ravel(), count), np.repeat(gy.ravel(), count),
                             (k + 0.5 + oz) * a], axis=1))
    pts = np.concatenate(out)
    return pts[np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0]))]


def section_walls(terrain: HeightGrid, *, ground_level_m: float) -> np.ndarray:
    """The four side walls of a section, ``(4, 4)``: axis, position, inward sign, top z (NaN: open).

    A side gets a wall where the terrain meets the grid edge higher than ``ground_level_m`` (a
    section cut out of a larger pile stays a section instead of collapsing outward); the wall reaches
    1 m above that edge. Sides at ground level stay open (the face side, for the approach).
    """
    z = np.nan_to_num(np.asarray(terrain.z, float))
    res = terrain.resolution_m
    nx, ny = z.shape
    x0, y0 = terrain.x0_m, terrain.y0_m
    sides = ((z[0, :], 0, x0, 1.0), (z[-1, :], 0, x0 + nx * res, -1.0),
             (z[:, 0], 1, y0, 1.0), (z[:, -1], 1, y0 + ny * res, -1.0))
    out = np.full((4, 4), np.nan)
    for k, (edge, axis, pos, sign) in enumerate(sides):
        top = float(edge.max())
        out[k, 0], out[k, 2] = axis, sign
        if top > ground_level_m:
            out[k, 1], out[k, 3] = pos, top + WALL_HEIGHT_ABOVE_EDGE_M
    return out


@dataclass
class _Env:
    first: int
    count: int
    offset: np.ndarray  # where this pile's frame sits in the model [m]


class DemScene:
    """``E`` piles of spheres in one set of Warp arrays, each with its own kinematic bucket.

    Args:
        piles: One initial terrain per pile (world frame of that pile).
        material: The material, or one per pile.
        radius_m: Mean sphere radius [m].
        bucket: Bucket geometry, or None for a scene without one (settling, calibration).
        device: Warp device, ``"cpu"`` or ``"cuda"``.
        seed: Seed of the radii; the same seed gives the same scene, and the same run on the CPU.
        walls: Hold each section's cut sides with walls (:func:`section_walls`).
        dt_fraction: Time step as a fraction of the contact time of two mean spheres.
        rebuild_every: Steps between hash-grid rebuilds.
        particles: Optional explicit initial particles per pile (world frame), instead of filling ``piles``.
        explicit_grow: Start explicit particles shrunk too (they come from an FCC fill of the same fill
            distance).
    """

    def __init__(self, piles: Sequence[HeightGrid], *, material: DemMaterial | Sequence[DemMaterial],
                 radius_m: float = 0.1, bucket: Bucket | None = None, device: str = "cpu", seed: int = 0,
                 walls: bool = True, dt_fraction: float = 1.0 / 12.0, rebuild_every: int = 8,
                 particles: Sequence[np.ndarray] | None = None, explicit_grow: bool = False):
        init_warp()
        import warp as wp

        from . import kernels

        if len(piles) == 0:
            raise InputError("a DEM scene needs at least one pile")
        if not radius_m > 0:
            raise InputError(f"particle radius must be positive, got {radius_m}")
        mats = [material] * len(piles) if isinstance(material, DemMaterial) else list(material)
        if len(mats) != len(piles):
            raise InputError(f"{len(mats)} materials for {len(piles)} piles")
        self._wp, self._k = wp, kernels
        self.piles, self.materials, self.bucket, self.device = list(piles), mats, bucket, device
        self.radius_m, self.seed, self.rebuild_every = float(radius_m), int(seed), int(rebuild_every)
        rng = np.random.default_rng(seed)
        r = self.radius_m
        mean_cube = 1.0 + RADIUS_SPREAD**2  # E[(1 + u)^3] for u uniform in +-spread
        # Nearest-neighbour distance of an FCC lattice of mean spheres at the material's packing.
        fill = [2.0 * r * (math.pi / (3.0 * math.sqrt(2.0)) * mean_cube / m.packing_fraction) ** (1 / 3)
                for m in mats]
        if particles is None:
            particles = [fcc_particles(p, distance_m=d) for p, d in zip(self.piles, fill, strict=True)]
        width = max(max(p.shape[0], p.shape[1]) * p.resolution_m for p in self.piles)
        stride = width + 8.0
        side = math.ceil(math.sqrt(len(self.piles)))
        xs, rs, ms, envs, shrink = [], [], [], [], []
        self.envs: list[_Env] = []
        first = 0
        for e, (pile, pts, mat) in enumerate(zip(self.piles, particles, mats, strict=True)):
            pts = np.asarray(pts, float)
            if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
                raise InputError(f"pile {e}: no particles (empty or flat terrain?)")
            offset = np.array([(e % side) * stride - pile.x0_m, (e // side) * stride - pile.y0_m, 0.0])
            rad = r * (1.0 + rng.uniform(-RADIUS_SPREAD, RADIUS_SPREAD, len(pts)))
            # The spheres start shrunk so that none overlaps (``grow`` brings them to size): stored
            # overlap energy, or a loose lattice's free fall, blew a 60-degree cone flat in a second.
            shrink.append(np.full(len(pts), min(1.0, fill[e] / (2.0 * r * (1.0 + RADIUS_SPREAD)))
                                  if particles is None or explicit_grow else 1.0))
            xs.append(pts + offset)
            rs.append(rad)
            ms.append(mat.solid_density_kg_m3 * 4.0 / 3.0 * math.pi * rad**3)
            envs.append(np.full(len(pts), e, np.int32))
            self.envs.append(_Env(first, len(pts), offset))
            first += len(pts)
        n = first
        self._radius_host = np.concatenate(rs).astype(np.float32)
        f32 = np.float32
        self.x = wp.array(np.concatenate(xs).astype(f32), dtype=wp.vec3, device=device)
        self.v = wp.zeros(n, dtype=wp.vec3, device=device)
        self.w = wp.zeros(n, dtype=wp.vec3, device=device)
        self._shrink = np.concatenate(shrink)
        self.radius = wp.array((self._radius_host * self._shrink).astype(f32), dtype=float, device=device)
        self.grown = bool(np.all(self._shrink == 1.0))
        self.mass = wp.array(np.concatenate(ms).astype(f32), dtype=float, device=device)
        self.active = wp.ones(n, dtype=wp.int32, device=device)
        self.env = wp.array(np.concatenate(envs), dtype=wp.int32, device=device)
        self._hist = [(wp.full((n, kernels.MAX_NEIGHBOURS), -1, dtype=wp.int32, device=device),
                       wp.zeros((n, 2 * kernels.MAX_NEIGHBOURS), dtype=wp.vec3, device=device),
                       wp.zeros((n, 2 * kernels.BOUNDARY_SLOTS), dtype=wp.vec3, device=device))
                      for _ in range(2)]
        self.force = wp.zeros(n, dtype=wp.vec3, device=device)
        self.torque = wp.zeros(n, dtype=wp.vec3, device=device)
        self.roll = wp.zeros(n, dtype=wp.vec3, device=device)
        wall = [section_walls(p, ground_level_m=2.0 * r) if walls else np.full((4, 4), np.nan)
                for p in self.piles]
        for e, wl in enumerate(wall):
            wl[:, 1] += np.where(wl[:, 0] == 0, self.envs[e].offset[0], self.envs[e].offset[1])
        self.walls_m = np.stack(wall)
        self.walls = wp.array(self.walls_m.astype(f32), dtype=wp.vec4, device=device)
        tm = (bucket.mesh() if bucket is not None else _far_triangle())
        verts = np.asarray(tm.vertices, f32)
        self.mesh = wp.Mesh(points=wp.array(verts, dtype=wp.vec3, device=device),
                            indices=wp.array(np.asarray(tm.faces, np.int32).ravel(), dtype=int,
                                             device=device))
        self._bucket_reach = float(np.linalg.norm(verts, axis=1).max())
        self.step_index = wp.zeros(1, dtype=wp.int32, device=device)
        self._search = 2.0 * r * (1.0 + RADIUS_SPREAD) + 0.5 * r
        # Cells hash into a dims^3 table: about one cell per particle; a CPU build clears it all.
        dims = int(np.clip(np.ceil(n ** (1.0 / 3.0)), 8, 128))
        self.grid = wp.HashGrid(dims, dims, dims, device=device)
        self._since_build = self.rebuild_every
        # One contact law per pile (its material); the time step suits the stiffest of them.
        self.dt_s = dt_fraction * min(m.contact_time_s(r) for m in mats)
        per_pile = [self._params(m) for m in mats]
        self.params = per_pile[0]
        self.pile_params = wp.array(per_pile, dtype=kernels.Params, device=device)
        self.sim_time_s, self.steps = 0.0, 0
        self._host_cache: dict[str, np.ndarray] = {}
        self.park_all()

    def _params(self, m: DemMaterial):
        p = self._k.Params()
        r = self.radius_m
        p.dt = self.dt_s
        p.gravity = 9.81
        p.kn = m.normal_stiffness(r)
        p.kt = 2.0 / 7.0 * p.kn
        p.damping = m.damping_ratio
        p.mu, p.mu_wall, p.mu_bucket = m.friction, m.wall_friction, m.bucket_friction
        p.mu_roll = m.rolling_friction
        p.mu_roll_wall = m.wall_rolling_friction
        p.cohesion_n = m.cohesion_pa * (2.0 * r) ** 2
        p.search_radius = self._search
        p.bucket_reach = self._bucket_reach
        return p

    # ---- sizes and host views ---------------------------------------------------------------------
    @property
    def env_count(self) -> int:
        return len(self.envs)

    @property
    def particle_count(self) -> int:
        return int(self.x.shape[0])

    def _host(self, name: str) -> np.ndarray:
        if name not in self._host_cache:
            self._host_cache[name] = getattr(self, name).numpy()
        return self._host_cache[name]

    def _slice(self, env: int) -> slice:
        e = self.envs[env]
        return slice(e.first, e.first + e.count)

    def active_mask(self, env: int | None = None) -> np.ndarray:
        a = self._host("active") != 0
        return a if env is None else a[self._slice(env)]

    def positions(self, env: int, *, active_only: bool = True) -> np.ndarray:
        """Particle centres of one pile in its own world frame, ``(N, 3)`` [m].

        Rounded to float32 (what a USD stage of the run holds), so that maps made from this scene and
        from its exported stage agree bit for bit.
        """
        q = (self._host("x")[self._slice(env)].astype(np.float64) - self.envs[env].offset)
        q = q.astype(np.float32).astype(np.float64)
        return q[self.active_mask(env)] if active_only else q

    def radii(self, env: int, *, active_only: bool = True) -> np.ndarray:
        r = self._radius_host[self._slice(env)].astype(np.float64)
        return r[self.active_mask(env)] if active_only else r

    def velocities(self, env: int, *, active_only: bool = True) -> np.ndarray:
        v = self._host("v")[self._slice(env)].astype(np.float64)
        return v[self.active_mask(env)] if active_only else v

    def remaining_fractions(self) -> list[float]:
        """Share of each pile's particles still in the simulation (only a load removes them)."""
        a = self.active_mask()
        return [float(a[self._slice(e)].mean()) for e in range(self.env_count)]

    def remove(self, env: int, local_index: np.ndarray) -> int:
        """Take particles of one pile out of the simulation; returns how many active ones left."""
        idx = np.asarray(local_index, np.int64) + self.envs[env].first
        a = self.active.numpy()
        was = int((a[idx] != 0).sum())
        a[idx] = 0
        self.active.assign(a)
        self._host_cache.clear()
        return was

    # ---- the bucket schedule ---------------------------------------------------------------------
    def _park_pose(self, env: int) -> np.ndarray:
        p = self.piles[env]
        return np.array([p.x0_m, p.y0_m, PARK_HEIGHT_M, 0.0, 0.0, 0.0, 1.0])

    def park_all(self) -> None:
        """Every bucket parked above its pile (settling, calibration)."""
        poses = np.stack([self._park_pose(e) for e in range(self.env_count)])[None]
        self.set_schedule(poses, np.zeros((1, self.env_count, 3)), np.zeros((1, self.env_count, 3)))

    def set_schedule(self, poses: np.ndarray, lin: np.ndarray, ang: np.ndarray) -> None:
        """Bucket poses ``(S, E, 7)`` (lip xyz in the pile frame, quaternion xyzw) and velocities
        ``(S, E, 3)`` for the next ``S`` steps; a pose of NaN parks that bucket."""
        wp = self._wp
        poses = np.array(poses, float)
        for e in range(self.env_count):
            parked = ~np.isfinite(poses[:, e]).all(axis=1)
            poses[parked, e] = self._park_pose(e)
            poses[:, e, :3] += self.envs[e].offset
        lin, ang = np.nan_to_num(np.asarray(lin, float)), np.nan_to_num(np.asarray(ang, float))
        self.schedule_steps = len(poses)
        self.bucket_pose = wp.array(poses.astype(np.float32), dtype=wp.transform, device=self.device)
        self.bucket_v = wp.array(lin.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.bucket_w = wp.array(ang.astype(np.float32), dtype=wp.vec3, device=self.device)
        self.draft = wp.zeros((len(poses), self.env_count), dtype=wp.vec3, device=self.device)
        self.step_index.zero_()

    def draft_force_n(self) -> np.ndarray:
        """Force of the particles on each bucket at each scheduled step, ``(S, E, 3)`` [N]."""
        return self.draft.numpy().astype(np.float64)

    # ---- time ------------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance every pile by ``n`` steps of ``dt_s`` along the current bucket schedule."""
        wp, k = self._wp, self._k
        count = self.particle_count
        for _ in range(n):
            if self._since_build >= self.rebuild_every:
                self.grid.build(self.x, self._search)
                self._since_build = 0
            old, new = self._hist
            wp.launch(k.forces, dim=count, device=self.device, inputs=[
                self.grid.id, self.x, self.v, self.w, self.radius, self.mass, self.active, self.env,
                old[0], old[1], old[2], self.walls, self.mesh.id, self.bucket_pose, self.bucket_v,
                self.bucket_w, self.step_index, self.pile_params, new[0], new[1], new[2], self.force,
                self.torque, self.roll, self.draft])
            wp.launch(k.integrate, dim=count, device=self.device, inputs=[
                self.x, self.v, self.w, self.radius, self.mass, self.active, self.force, self.torque,
                self.roll, self.step_index, self.schedule_steps - 1, self.params])
            self._hist = [new, old]
            self._since_build += 1
            self.sim_time_s += self.dt_s
            self.steps += 1
        self._host_cache.clear()

    def max_speeds_m_s(self) -> np.ndarray:
        """The fastest active particle's speed per pile [m/s]."""
        out = self._wp.zeros(self.env_count, dtype=float, device=self.device)
        self._wp.launch(self._k.max_speed_sq, dim=self.particle_count, device=self.device,
                        inputs=[self.v, self.active, self.env, out])
        return np.sqrt(out.numpy().astype(np.float64))

    def grow(self, *, time_s: float = 0.4, stages: int = 8) -> None:
        """Bring shrunk spheres to their radius in ``stages`` steps over ``time_s`` (buckets parked)."""
        self.park_all()
        chunk = max(1, round(time_s / stages / self.dt_s))
        for k in range(1, stages + 1):
            s = self._shrink + (1.0 - self._shrink) * k / stages
            self.radius.assign((self._radius_host * s).astype(np.float32))
            self.step(chunk)
        self.grown = True

    def settle(self, *, max_time_s: float = 4.0, speed_m_s: float = 0.05, min_time_s: float = 0.5,
               check_s: float = 0.25) -> float:
        """Step (buckets parked) until every particle is slower than ``speed_m_s`` or time runs out.

        Returns the simulated settling time [s].
        """
        t0 = self.sim_time_s
        if not self.grown:
            self.grow()
        self.park_all()
        chunk = max(1, round(check_s / self.dt_s))
        while self.sim_time_s - t0 < max_time_s - 1e-9:
            self.step(chunk)
            if self.sim_time_s - t0 >= min_time_s and self.max_speeds_m_s().max() < speed_m_s:
                break
        return self.sim_time_s - t0

    # ---- checkpoints ----------------------------------------------------------------------------
    def checkpoint(self) -> dict[str, np.ndarray]:
        old = self._hist[0]
        return {"x": self.x.numpy(), "v": self.v.numpy(), "w": self.w.numpy(), "active": self.active.numpy(),
                "ids": old[0].numpy(), "xi": old[1].numpy(), "bxi": old[2].numpy(),
                "sim_time_s": np.array(self.sim_time_s), "steps": np.array(self.steps)}

    def save_checkpoint(self, path: Path) -> None:
        path = Path(path)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, **self.checkpoint())
        tmp.replace(path)  # atomic: a killed run never leaves half a checkpoint

    def load_checkpoint(self, path: Path) -> None:
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in f.files}
        except (OSError, ValueError) as err:
            raise StoreError(f"{path}: not a readable DEM checkpoint ({err})") from err
        if data["x"].shape[0] != self.particle_count:
            raise StoreError(f"{path}: {data['x'].shape[0]} particles, scene has {self.particle_count}")
        for name in ("x", "v", "w", "active"):
            getattr(self, name).assign(data[name])
        for arr, name in zip(self._hist[0], ("ids", "xi", "bxi"), strict=True):
            arr.assign(data[name])
        self.sim_time_s, self.steps = float(data["sim_time_s"]), int(data["steps"])
        self._since_build = self.rebuild_every
        self._host_cache.clear()


def _far_triangle():
    """A scene without a bucket still passes a mesh to the kernel: one triangle far away."""
    import trimesh

    return trimesh.Trimesh(vertices=[[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], faces=[[0, 1, 2]], process=False)
