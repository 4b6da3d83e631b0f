"""A Newton implicit-MPM scene: granular piles from height maps, a ground plane, kinematic buckets.

One :class:`MpmScene` holds ``E`` independent piles (environments) side by side in one Newton model,
each with its own kinematic bucket, so one solver step advances every pile at once (GPU throughput).
Piles are placed ``env_stride_m`` apart along x, far enough that their grids never touch; each pile
keeps its own world frame (the pile's height map coordinates) in this API, the offset is internal.

Particles fill the terrain volume on a regular lattice of ``spacing_m``: in each column every lattice
point below the terrain height is a particle of mass ``bulk_density * spacing^3``. Heights are any
:class:`~wam.geometry.grid.HeightGrid`, so a user may start from any terrain and let it settle with
no bucket at all (:meth:`MpmScene.settle`).

The bucket is a closed triangle mesh (:meth:`wam.geometry.bucket.Bucket.mesh`) on a kinematic body;
its pose and velocity are written every step (``body_q``/``body_qd``, Newton's "forward" collider
velocity mode). Heightfields are not MPM colliders in Newton 1.8, so the ground is a plane at z = 0.
Particles leave the simulation by losing Newton's ``ParticleFlags.ACTIVE`` flag: arrays keep their
size, the solver ignores them.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wam.datagen.particle_piles import PARK_HEIGHT_M
from wam.datagen.warp_env import init_warp
from wam.errors import InputError, StoreError
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import HeightGrid
from wam.schemas.atomic_store import atomic_write

from .materials import MpmMaterial
from .settings import COARSE, SolverSettings

__all__ = [
    "WALL_BELOW_GROUND_M",
    "MpmScene",
    "collider_bucket_mesh",
    "particles_from_heights",
]

WALL_BELOW_GROUND_M = 1.0  # how deep the section walls reach under the ground plane [m]


def particles_from_heights(
    terrain: HeightGrid, *, spacing_m: float, jitter: float = 0.0, rng: np.random.Generator | None = None
) -> np.ndarray:
    """Lattice particles filling the volume under ``terrain`` (world frame), shape ``(N, 3)`` [m].

    Columns sit at ``x0 + (i + 0.5) s`` (s = ``spacing_m``) over the grid's extent, layers at
    ``(k + 0.5) s``; a point is kept when it is below the height of the cell it falls in. NaN cells
    hold no material. ``jitter`` (fraction of s, uniform) breaks the lattice's symmetry; it needs ``rng``.
    """
    if not spacing_m > 0:
        raise InputError(f"particle spacing must be positive, got {spacing_m}")
    z = np.asarray(terrain.z, float)
    nx, ny = z.shape
    ext_x, ext_y = nx * terrain.resolution_m, ny * terrain.resolution_m
    xs = terrain.x0_m + (np.arange(int(np.floor(ext_x / spacing_m))) + 0.5) * spacing_m
    ys = terrain.y0_m + (np.arange(int(np.floor(ext_y / spacing_m))) + 0.5) * spacing_m
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    i, j = terrain.index_of(gx, gy)
    h = z[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)]
    h = np.where(np.isfinite(h), h, 0.0)
    layers = np.floor(h / spacing_m + 0.5).astype(np.int64)  # lattice points with (k + 0.5) s < h
    count = np.maximum(layers, 0)
    cx = np.repeat(gx.ravel(), count.ravel())
    cy = np.repeat(gy.ravel(), count.ravel())
    starts = np.cumsum(count.ravel()) - count.ravel()
    k = np.arange(int(count.sum())) - np.repeat(starts, count.ravel())
    pts = np.stack([cx, cy, (k + 0.5) * spacing_m], axis=1)
    if jitter > 0:
        if rng is None:
            raise ValueError("jitter needs an rng")
        pts += rng.uniform(-0.5, 0.5, pts.shape) * jitter * spacing_m
        pts[:, 2] = np.maximum(pts[:, 2], 0.25 * spacing_m)
    return pts


def collider_bucket_mesh(bucket: Bucket, *, margin_m: float, keep_cavity: bool = True):
    """The triangle mesh of the bucket's MPM collider, to be thickened by a shape margin ``margin_m`` [m].

    Newton's collider distance is ``d - margin``: every plate grows by ``margin_m`` on both sides. A
    bare 3 cm plate is far thinner than a grid voxel and the cut material leaks through it or piles
    up ahead of it (docs/mpm.md); thickened, the grid resolves it. With ``keep_cavity`` the mesh is
    that of a bucket ``2 margin`` wider, ``margin`` taller, with a heel radius ``margin`` larger,
    moved ``margin`` back, so that after thickening the lip's front, the side, back and top plates'
    inner faces and the heel arc lie where ``bucket``'s do; only the floor cannot keep both faces:
    its upper face rises by ``margin_m`` and its lower face sinks by ``margin_m`` below the lip path.
    Returns a ``trimesh.Trimesh`` in the bucket frame.
    """
    from dataclasses import replace

    if margin_m <= 0 or not keep_cavity:
        return bucket.mesh()
    grown = replace(bucket, width_m=bucket.width_m + 2.0 * margin_m,
                    back_height_m=bucket.back_height_m + margin_m,
                    corner_radius_m=bucket.corner_radius_m + margin_m)
    mesh = grown.mesh()
    mesh.apply_translation([-margin_m, 0.0, 0.0])
    return mesh


# One bucket's command: its pose (None: parked above the scene), linear [m/s] and angular [rad/s] velocity.
BucketCommand = tuple[BucketPose | None, np.ndarray | None, np.ndarray | None]


def _quat_xyzw(rot: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(rot).as_quat()  # scalar-last, Warp's layout


@dataclass
class _Env:
    first: int
    count: int
    offset: np.ndarray  # world offset of this pile inside the Newton model [m]
    body: int


class MpmScene:
    """``E`` granular piles in one Newton implicit-MPM model, each with a kinematic bucket.

    Args:
        piles: One initial terrain per environment (world frame of that pile).
        material: The granular material (Newton parameters and densities), or one per pile.
        settings: Solver settings (spacing, time step, iterations...).
        bucket: Bucket geometry, or None for a scene without a bucket (settling, calibration).
        device: Warp device, ``"cpu"`` or ``"cuda"``.
        seed: Seed of the lattice jitter; the same seed reproduces the run on the CPU.
        jitter: Lattice jitter as a fraction of the spacing.
        env_stride_m: Distance between piles along x in the model [m].
        particles: Optional explicit initial particles per environment (world frame), instead of
            filling ``piles``; used to resume from a checkpoint.
        walls: Static frictional walls on the sides of each pile's grid where the terrain meets the
            grid edge with material (a section cut out of a larger pile stays a section instead of
            collapsing outward); sides where the terrain is at ground level stay open.
    """

    def __init__(
        self,
        piles: Sequence[HeightGrid],
        *,
        material: MpmMaterial | Sequence[MpmMaterial],
        settings: SolverSettings = COARSE,
        bucket: Bucket | None = None,
        device: str = "cpu",
        seed: int = 0,
        jitter: float = 0.1,
        env_stride_m: float | None = None,
        particles: Sequence[np.ndarray] | None = None,
        walls: bool = False,
    ):
        init_warp()
        import newton
        import warp as wp
        from newton.solvers import SolverImplicitMPM

        if len(piles) == 0:
            raise InputError("an MPM scene needs at least one pile")
        materials = [material] * len(piles) if isinstance(material, MpmMaterial) else list(material)
        if len(materials) != len(piles):
            raise InputError(f"{len(materials)} materials for {len(piles)} piles")
        self.materials = materials
        self.material = materials[0]
        self.settings = settings
        self.bucket = bucket
        self.device = device
        self.seed = seed
        self.piles = list(piles)
        if particles is None:
            rng = np.random.default_rng(seed)
            particles = [particles_from_heights(p, spacing_m=settings.spacing_m, jitter=jitter, rng=rng)
                         for p in piles]

        builder = newton.ModelBuilder(up_axis=newton.Axis.Z, gravity=(0.0, 0.0, -9.81))
        SolverImplicitMPM.register_custom_attributes(builder)
        offsets, x_far = self._layout(self.piles, settings, env_stride_m)
        self._add_ground(builder, self.piles, x_far)
        mesh = None
        if bucket is not None:
            tm = collider_bucket_mesh(bucket, margin_m=settings.collider_margin_m,
                                      keep_cavity=settings.collider_keep_cavity)
            mesh = newton.Mesh(np.asarray(tm.vertices, np.float32), np.asarray(tm.faces, np.int32).ravel())
        self.envs: list[_Env] = []
        for e, (pts, offset, mat) in enumerate(zip(particles, offsets, materials, strict=True)):
            self.envs.append(self._add_env(builder, e, pts, offset, mat, mesh=mesh))
            if walls:
                self._add_walls(builder, self.piles[e], offset, mat)
        self.model = builder.finalize(device=device)
        self._assign_materials()
        self.state = self.model.state()
        self._wp = wp
        self._newton = newton
        self.sim_time_s = 0.0
        self.steps = 0
        # Host copies of particle arrays, valid until the particles next change (a step, a removal, a
        # restore): per-pile readers would otherwise copy the whole model's arrays once per pile.
        self._host_cache: dict[str, np.ndarray] = {}
        self._write_bodies({e: (None, None, None) for e in range(len(self.envs))})
        self.solver = SolverImplicitMPM(self.model, settings.newton_config())
        self.solver.reset(self.state)

    @staticmethod
    def _layout(piles: Sequence[HeightGrid], settings: SolverSettings,
                env_stride_m: float | None) -> tuple[list[np.ndarray], float]:
        """Model-frame offset of each pile (side by side along x, ``env_stride_m`` apart) and the
        half-extent in x of the ground that covers them all [m]."""
        extents = [(p.x0_m, p.x0_m + p.shape[0] * p.resolution_m) for p in piles]
        width = max(hi - lo for lo, hi in extents)
        stride = env_stride_m if env_stride_m is not None else width + 16.0 * settings.voxel_size_m + 10.0
        offsets = [np.array([e * stride - lo + extents[0][0], 0.0, 0.0]) for e, (lo, _) in enumerate(extents)]
        x_far = max(abs(extents[0][0]), abs(extents[0][0] + (len(piles) - 1) * stride + width))
        return offsets, x_far

    def _add_ground(self, builder, piles: Sequence[HeightGrid], x_far: float) -> None:
        import newton

        # Newton's MPM rasterises an "infinite" plane as a 1000 m square mesh centred on the origin
        # (implicit_mpm_model._get_shape_mesh): piles laid out past x = 500 m fell through the ground.
        # The ground is a finite plane, then, centred on the origin and covering every pile.
        y_far = max(max(abs(p.y0_m), abs(p.y0_m + p.shape[1] * p.resolution_m)) for p in piles)
        margin = 50.0
        builder.add_shape_plane(plane=(0.0, 0.0, 1.0, 0.0), width=2.0 * (x_far + margin),
                                length=2.0 * (y_far + margin), label="ground_plane",
                                cfg=newton.ModelBuilder.ShapeConfig(mu=self.material.ground_friction))

    def _add_env(self, builder, e: int, pts: np.ndarray, offset: np.ndarray, mat: MpmMaterial, *,
                 mesh) -> _Env:
        """Pile ``e``'s particles (world frame ``pts``, moved by ``offset``) and its kinematic bucket."""
        import newton

        s = self.settings.spacing_m
        mass = mat.bulk_density_kg_m3 * s**3
        pts = np.asarray(pts, float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
            raise InputError(f"pile {e}: no particles (empty or flat terrain?)")
        first = builder.particle_count
        builder.add_particles(
            pos=[tuple(p) for p in (pts + offset)],
            vel=[(0.0, 0.0, 0.0)] * len(pts),
            mass=[mass] * len(pts),
            radius=[0.5 * s] * len(pts),
        )
        body = -1
        if mesh is not None:
            body = builder.add_body(is_kinematic=True, label=f"bucket_{e}")
            builder.add_shape_mesh(
                body, mesh=mesh,
                cfg=newton.ModelBuilder.ShapeConfig(mu=mat.bucket_friction, density=0.0,
                                                    margin=self.settings.collider_margin_m),
            )
        return _Env(first, len(pts), offset, body)

    def _assign_materials(self) -> None:
        """Each particle's Newton material parameters, from its pile's material."""
        for key in self.materials[0].newton_parameters():
            values = np.concatenate([np.full(env.count, m.newton_parameters()[key], np.float32)
                                     for env, m in zip(self.envs, self.materials, strict=True)])
            getattr(self.model.mpm, key).assign(values)

    @staticmethod
    def _add_walls(builder, terrain: HeightGrid, offset: np.ndarray, material: MpmMaterial) -> None:
        import newton
        import warp as wp

        z = np.nan_to_num(np.asarray(terrain.z, float))
        res = terrain.resolution_m
        nx, ny = z.shape
        x0, y0 = terrain.x0_m + offset[0], terrain.y0_m + offset[1]
        x1, y1 = x0 + nx * res, y0 + ny * res
        t = 0.5  # wall half-thickness [m]
        cfg = newton.ModelBuilder.ShapeConfig(mu=material.ground_friction, density=0.0)
        sides = {  # edge heights, wall centre, half extents
            "x-": (z[0, :], (x0 - t, 0.5 * (y0 + y1)), (t, 0.5 * (y1 - y0) + 2 * t)),
            "x+": (z[-1, :], (x1 + t, 0.5 * (y0 + y1)), (t, 0.5 * (y1 - y0) + 2 * t)),
            "y-": (z[:, 0], (0.5 * (x0 + x1), y0 - t), (0.5 * (x1 - x0) + 2 * t, t)),
            "y+": (z[:, -1], (0.5 * (x0 + x1), y1 + t), (0.5 * (x1 - x0) + 2 * t, t)),
        }
        for edge, (cx, cy), (hx, hy) in sides.values():
            top = float(edge.max())
            if top <= 2 * res:
                continue
            # From WALL_BELOW_GROUND_M under the ground to 1 m above the edge. A wall whose bottom face
            # lay on the ground plane pushed particles caught at its foot out through that face, under
            # the plane, and they fell (a CPU scene leaked 5 of 530 in two scoops; a GPU scoop's map read
            # -965 m). Sunk into the ground, the wall's nearest face there is its side.
            lo, hi = -WALL_BELOW_GROUND_M, top + 1.0
            centre = wp.vec3(cx, cy, 0.5 * (lo + hi))
            builder.add_shape_box(body=-1, xform=wp.transform(centre, wp.quat_identity()),
                                  hx=hx, hy=hy, hz=0.5 * (hi - lo), cfg=cfg)

    # ---- sizes ---------------------------------------------------------------------------------
    @property
    def env_count(self) -> int:
        return len(self.envs)

    @property
    def particle_count(self) -> int:
        return int(self.model.particle_count)

    def _host(self, name: str) -> np.ndarray:
        """Read-only host copy of ``particle_q``, ``particle_qd``, ``particle_flags`` or ``particle_mass``."""
        arr = self._host_cache.get(name)
        if arr is None:
            owner = self.model if name in ("particle_flags", "particle_mass") else self.state
            arr = getattr(owner, name).numpy()
            arr.setflags(write=False)
            self._host_cache[name] = arr
        return arr

    def _particles_changed(self) -> None:
        self._host_cache.pop("particle_q", None)
        self._host_cache.pop("particle_qd", None)
        self._host_cache.pop("particle_flags", None)

    def active_mask(self, env: int | None = None) -> np.ndarray:
        """Boolean mask of particles still in the simulation (all, or of one environment)."""
        flags = self._host("particle_flags")
        active = (flags & int(self._newton.ParticleFlags.ACTIVE)) != 0
        return active if env is None else active[self._slice(env)]

    def remaining_fractions(self) -> list[float]:
        """Share of each pile's particles still in the simulation (only a load removes them)."""
        active = self.active_mask()
        return [float(active[self._slice(e)].mean()) for e in range(len(self.envs))]

    def _slice(self, env: int) -> slice:
        e = self.envs[env]
        return slice(e.first, e.first + e.count)

    # ---- particles -----------------------------------------------------------------------------
    def positions(self, env: int, *, active_only: bool = True) -> np.ndarray:
        """Particle positions of one pile in its own world frame, ``(N, 3)`` [m]."""
        q = self._host("particle_q")[self._slice(env)].astype(np.float64) - self.envs[env].offset
        return q[self.active_mask(env)] if active_only else q

    def velocities(self, env: int, *, active_only: bool = True) -> np.ndarray:
        qd = self._host("particle_qd")[self._slice(env)].astype(np.float64)
        return qd[self.active_mask(env)] if active_only else qd

    def active_mass_kg(self, env: int) -> float:
        m = self._host("particle_mass")[self._slice(env)].astype(np.float64)
        return float(m[self.active_mask(env)].sum())

    def remove(self, env: int, local_index: np.ndarray) -> int:
        """Take particles of one pile out of the simulation (the load leaving with the bucket).

        ``local_index`` indexes the pile's particle array (``positions(env, active_only=False)``).
        Returns how many active particles were removed.
        """
        idx = np.asarray(local_index, np.int64) + self.envs[env].first
        flags = self.model.particle_flags.numpy()
        active_flag = int(self._newton.ParticleFlags.ACTIVE)
        was = (flags[idx] & active_flag) != 0
        flags[idx] &= ~active_flag
        self.model.particle_flags.assign(flags)
        qd = self.state.particle_qd.numpy()
        qd[idx] = 0.0
        self.state.particle_qd.assign(qd)
        self._particles_changed()
        self.solver.notify_model_changed(self._newton.ModelFlags.MODEL_PROPERTIES)
        return int(was.sum())

    # ---- bucket --------------------------------------------------------------------------------
    def _write_bodies(self, poses: Mapping[int, BucketCommand]) -> None:
        """Write the buckets' poses and velocities of several piles in one host round trip."""
        poses = {env: cmd for env, cmd in poses.items() if self.envs[env].body >= 0}
        if not poses:
            return  # no bucket in this scene
        q = self.state.body_q.numpy()
        qd = self.state.body_qd.numpy()
        for env, (pose, velocity, angular) in poses.items():
            e = self.envs[env]
            if pose is None:
                centre = e.offset + np.array([self.piles[env].x0_m, self.piles[env].y0_m, PARK_HEIGHT_M])
                pos, quat = centre, np.array([0.0, 0.0, 0.0, 1.0])
            else:
                pos, quat = np.asarray(pose.lip_xyz, float) + e.offset, _quat_xyzw(pose.rotation())
            q[e.body] = np.concatenate([pos, quat])
            lin = np.zeros(3) if velocity is None else np.asarray(velocity, float)
            ang = np.zeros(3) if angular is None else np.asarray(angular, float)
            qd[e.body] = np.concatenate([lin, ang])
        self.state.body_q.assign(q)
        self.state.body_qd.assign(qd)

    def set_bucket(self, env: int, pose: BucketPose | None, *, velocity_m_s: np.ndarray | None = None,
                   angular_rad_s: np.ndarray | None = None) -> None:
        """Place one pile's bucket (None parks it above the scene) with its linear/angular velocity."""
        self.set_buckets({env: (pose, velocity_m_s, angular_rad_s)})

    def set_buckets(self, poses: Mapping[int, BucketCommand]) -> None:
        """Place several piles' buckets at once: ``{env: (pose or None, velocity [m/s], angular [rad/s])}``.

        One host round trip for all of them; a GPU step of many piles otherwise spends its time in
        per-pile copies.
        """
        if self.bucket is None:
            raise InputError("this MPM scene has no bucket")
        self._write_bodies(poses)

    # ---- time ----------------------------------------------------------------------------------
    def step(self, n: int = 1) -> None:
        """Advance every pile by ``n`` steps of ``settings.dt_s``."""
        dt = self.settings.dt_s
        for _ in range(n):
            self.solver.step(self.state, self.state, None, None, dt)
            if self.bucket is not None:
                # Push any particle that ended inside a plate back out (thin plates, coarse grid).
                self.solver.project_outside(self.state, self.state, dt)
            self.sim_time_s += dt
            self.steps += 1
        self._particles_changed()

    def max_speed_m_s(self) -> float:
        qd = self._host("particle_qd")
        act = self.active_mask()
        return float(np.linalg.norm(qd[act], axis=1).max()) if act.any() else 0.0

    def settle(self, *, max_time_s: float | None = None, speed_m_s: float | None = None,
               min_time_s: float = 0.5) -> float:
        """Step until every particle is slower than ``speed_m_s`` (checked every 0.25 s) or time runs out.

        Returns the simulated settling time [s].
        """
        max_time_s = self.settings.max_settle_s if max_time_s is None else max_time_s
        speed = self.settings.settle_speed_m_s if speed_m_s is None else speed_m_s
        chunk = max(1, round(0.25 / self.settings.dt_s))
        t0 = self.sim_time_s
        while self.sim_time_s - t0 < max_time_s - 1e-9:
            self.step(chunk)
            if self.sim_time_s - t0 >= min_time_s and self.max_speed_m_s() < speed:
                break
        return self.sim_time_s - t0

    # ---- checkpoints ---------------------------------------------------------------------------
    _STATE_ARRAYS = ("particle_elastic_strain", "particle_Jp", "particle_qd_grad", "particle_stress",
                     "particle_transform")

    def checkpoint(self) -> dict[str, np.ndarray]:
        """Particle state (positions, velocities, flags, MPM history) as numpy arrays."""
        out = {
            "particle_q": self.state.particle_q.numpy(),
            "particle_qd": self.state.particle_qd.numpy(),
            "particle_flags": self.model.particle_flags.numpy(),
            "sim_time_s": np.array(self.sim_time_s),
            "steps": np.array(self.steps),
        }
        for name in self._STATE_ARRAYS:
            out[f"mpm_{name}"] = getattr(self.state.mpm, name).numpy()
        return out

    def save_checkpoint(self, path: Path) -> None:
        atomic_write(path, lambda f: np.savez(f, **self.checkpoint()))  # never half a checkpoint

    def restore(self, data: dict[str, np.ndarray], *, source: str = "checkpoint") -> None:
        """Load a :meth:`checkpoint` into this scene (same piles and particle counts)."""
        if data["particle_q"].shape[0] != self.particle_count:
            raise StoreError(
                f"{source}: {data['particle_q'].shape[0]} particles, scene has {self.particle_count}"
            )
        self.state.particle_q.assign(data["particle_q"])
        self.state.particle_qd.assign(data["particle_qd"])
        self.model.particle_flags.assign(data["particle_flags"])
        for name in self._STATE_ARRAYS:
            getattr(self.state.mpm, name).assign(data[f"mpm_{name}"])
        self.sim_time_s = float(data["sim_time_s"])
        self.steps = int(data["steps"])
        self._particles_changed()
        self.solver.notify_model_changed(self._newton.ModelFlags.MODEL_PROPERTIES)

    def load_checkpoint(self, path: Path) -> None:
        path = Path(path)
        try:
            with np.load(path) as f:
                data = {k: f[k] for k in f.files}
        except (OSError, ValueError, KeyError) as err:
            raise StoreError(f"{path}: not a readable MPM checkpoint ({err})") from err
        self.restore(data, source=str(path))
