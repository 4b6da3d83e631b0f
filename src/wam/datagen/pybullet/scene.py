"""A pybullet scene of rigid spheres on a pile section, with wam's bucket as a kinematic mesh body.

Spheres fill the volume under any :class:`~wam.geometry.grid.HeightGrid` in a close packing
(:func:`close_packed_centres`, 1 % wider than the largest sphere), with radii
drawn uniformly in ``radius_m * (1 +- spread)``; they settle under gravity before a scoop. Static
walls hold the section's cut sides (x-, y- and y+), the +x side is open ground for the approach. The
bucket is :meth:`wam.geometry.bucket.Bucket.mesh` as a concave triangle mesh on a massless body; each
step sets its pose and its linear and angular velocity, so contacts see the motion. Headless
(``pybullet.DIRECT``); one scene per process.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from wam.datagen.particle_piles import PARK_HEIGHT_M
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import HeightGrid

from .materials import SOLVER_ITERATIONS, SphereMaterial

__all__ = ["SphereScene", "close_packed_centres", "quaternion_wxyz"]

WALL_THICKNESS_M = 0.5
_RADIUS_BIN_M = 0.005  # radii are rounded to this so that spheres share collision shapes


def quaternion_wxyz(rot: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rot).as_quat()
    return np.array([w, x, y, z])


def close_packed_centres(terrain: HeightGrid, *, spacing_m: float) -> np.ndarray:
    """Sphere centres ``(N, 3)`` of a face-centred cubic packing filling the volume under ``terrain`` [m].

    Layers of triangular lattices ``spacing_m`` apart in-plane, ``sqrt(2/3) spacing_m`` apart in height,
    stacked ABC, so every sphere sits in a hollow of the layer below (a cubic lattice, one sphere on
    top of another, is an unstable stack that collapses into a flow). A centre is kept when it lies
    below the height of its cell; NaN cells hold none.
    """
    d = float(spacing_m)
    z = np.nan_to_num(np.asarray(terrain.z, float), nan=-np.inf)
    nx, ny = z.shape
    res = terrain.resolution_m
    x0, y0, x1, y1 = terrain.x0_m, terrain.y0_m, terrain.x0_m + nx * res, terrain.y0_m + ny * res
    dy, dz = d * np.sqrt(3.0) / 2.0, d * np.sqrt(2.0 / 3.0)
    top = float(np.max(z[np.isfinite(z)], initial=0.0))
    out = []
    for k in range(int(max(top - 0.5 * d, 0.0) // dz) + 1):
        ox, oy = (k % 3) * 0.5 * d, (k % 3) * dy / 3.0
        ys = np.arange(y0 + 0.5 * d + oy, y1 - 0.5 * d, dy)
        for r, yv in enumerate(ys):
            xs = np.arange(x0 + 0.5 * d + ox + (r % 2) * 0.5 * d, x1 - 0.5 * d, d)
            zc = 0.5 * d + k * dz
            i, j = terrain.index_of(xs, np.full_like(xs, yv))
            keep = zc < z[np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)]
            out.append(np.column_stack([xs[keep], np.full(keep.sum(), yv), np.full(keep.sum(), zc)]))
    return np.concatenate(out) if out else np.zeros((0, 3))


class SphereScene:
    """Spheres on one pile section and a kinematic bucket (see the module doc).

    Args:
        terrain: Initial heights of the section (world frame) [m].
        material: Friction, rolling friction and density of the spheres.
        radius_m: Mean sphere radius [m].
        spread: Radii are uniform in ``radius_m * [1 - spread, 1 + spread]`` (0: one radius).
        dt_s: Physics step [s].
        bucket: The bucket whose mesh is the tool.
        seed: Seed of the lattice jitter and the radii.
        walls: Hold the section's cut sides with static walls.
        solver_iterations: Contact solver iterations per step.
    """

    def __init__(self, terrain: HeightGrid, *, material: SphereMaterial, radius_m: float, spread: float,
                 dt_s: float, bucket: Bucket, seed: int, walls: bool = True,
                 solver_iterations: int = SOLVER_ITERATIONS):
        import pybullet as p

        self.p = p
        self.client = p.connect(p.DIRECT)
        self.dt_s = float(dt_s)
        self.material = material
        self.bucket = bucket
        self.radius_m = float(radius_m)
        cid = self.client
        p.setGravity(0.0, 0.0, -9.81, physicsClientId=cid)
        p.setTimeStep(self.dt_s, physicsClientId=cid)
        # Resting spheres creep with too few iterations: at Bullet's default 10 a 50 degree cone of
        # 0.18 m spheres spreads to 15 degrees, at 30 it keeps flowing at ~1 cm/s and loses ~0.3
        # degrees a second; at 100 it comes to rest (docs/chrono.md).
        iterations = int(solver_iterations)
        p.setPhysicsEngineParameter(numSolverIterations=iterations, deterministicOverlappingPairs=1,
                                    enableConeFriction=0, physicsClientId=cid)
        rng = np.random.default_rng(seed)
        r_max = radius_m * (1.0 + spread)
        centres = close_packed_centres(terrain, spacing_m=2.02 * r_max)
        centres[:, 2] = np.maximum(centres[:, 2], r_max)
        radii = rng.uniform(radius_m * (1 - spread), r_max, len(centres))
        radii = np.round(radii / _RADIUS_BIN_M) * _RADIUS_BIN_M
        if spread == 0:
            radii[:] = radius_m
        self._ground(terrain, walls=walls)
        shapes: dict[float, int] = {}
        self.ids = np.empty(len(centres), dtype=np.int64)
        self.masses = material.solid_density_kg_m3 * 4.0 / 3.0 * np.pi * radii.astype(np.float64) ** 3
        for k, (c, r) in enumerate(zip(centres, radii, strict=True)):
            key = float(r)
            if key not in shapes:
                shapes[key] = p.createCollisionShape(p.GEOM_SPHERE, radius=key, physicsClientId=cid)
            self.ids[k] = p.createMultiBody(float(self.masses[k]), shapes[key], basePosition=c.tolist(),
                                            useMaximalCoordinates=True, physicsClientId=cid)
            # Bullet multiplies the two bodies' coefficients of a contact: each sphere carries the
            # square root, so two spheres meet with the material's values.
            p.changeDynamics(int(self.ids[k]), -1, lateralFriction=np.sqrt(material.friction),
                             rollingFriction=np.sqrt(material.rolling_friction * key),
                             spinningFriction=np.sqrt(material.rolling_friction * key), restitution=0.0,
                             linearDamping=0.04, angularDamping=0.04, physicsClientId=cid)
        self.radii = radii.astype(np.float64)
        self.active = np.ones(len(self.ids), bool)
        mesh = bucket.mesh()
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=mesh.vertices.tolist(),
                                       indices=mesh.faces.ravel().tolist(),
                                       flags=p.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=cid)
        self.mesh_vertices = np.asarray(mesh.vertices, float)
        self.mesh_faces = np.asarray(mesh.faces, np.int64)
        nx, ny = terrain.shape
        self.park_xyz = np.array([terrain.x0_m + 0.5 * nx * terrain.resolution_m,
                                  terrain.y0_m + 0.5 * ny * terrain.resolution_m, PARK_HEIGHT_M])
        self.tool = p.createMultiBody(0.0, shape, basePosition=self.park_xyz.tolist(),
                                      useMaximalCoordinates=True, physicsClientId=cid)
        p.changeDynamics(self.tool, -1, lateralFriction=material.wall_friction / np.sqrt(material.friction),
                         physicsClientId=cid)
        self.pose = BucketPose(self.park_xyz.copy(), 0.0, 0.0, 0.0)
        self.time_s = 0.0

    def _ground(self, terrain: HeightGrid, *, walls: bool) -> None:
        p, cid = self.p, self.client
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
        ground = p.createMultiBody(0.0, plane, physicsClientId=cid)
        m = self.material
        p.changeDynamics(ground, -1, lateralFriction=np.sqrt(m.friction),
                         rollingFriction=np.sqrt(m.rolling_friction * self.radius_m), physicsClientId=cid)
        if not walls:
            return
        res = terrain.resolution_m
        nx, ny = terrain.shape
        x0, y0 = terrain.x0_m, terrain.y0_m
        x1, y1 = x0 + nx * res, y0 + ny * res
        h = float(np.nanmax(terrain.z)) + 2.0
        t = WALL_THICKNESS_M
        # The cut sides of the section: behind (x-) and both flanks; the face side (x+) is open.
        for centre, half in (((x0 - t / 2, (y0 + y1) / 2, h / 2), (t / 2, (y1 - y0) / 2 + t, h / 2)),
                             (((x0 + x1) / 2, y0 - t / 2, h / 2), ((x1 - x0) / 2 + t, t / 2, h / 2)),
                             (((x0 + x1) / 2, y1 + t / 2, h / 2), ((x1 - x0) / 2 + t, t / 2, h / 2))):
            box = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            wall = p.createMultiBody(0.0, box, basePosition=centre, physicsClientId=cid)
            p.changeDynamics(wall, -1, lateralFriction=m.wall_friction / np.sqrt(m.friction),
                             physicsClientId=cid)

    # ---- state -----------------------------------------------------------------------------------
    def positions(self) -> np.ndarray:
        """Sphere centres ``(N, 3)`` [m]."""
        p, cid = self.p, self.client
        return np.array([p.getBasePositionAndOrientation(int(b), physicsClientId=cid)[0] for b in self.ids],
                        dtype=np.float64).reshape(-1, 3)

    def velocities(self, mask: np.ndarray | None = None) -> np.ndarray:
        """Sphere velocities ``(N, 3)`` [m/s] (of the spheres of ``mask`` only, when given)."""
        p, cid = self.p, self.client
        ids = self.ids if mask is None else self.ids[mask]
        return np.array([p.getBaseVelocity(int(b), physicsClientId=cid)[0] for b in ids],
                        dtype=np.float64).reshape(-1, 3)

    def remove(self, index: np.ndarray) -> int:
        """Take spheres out of the scene (a load emptied elsewhere); returns how many."""
        index = np.asarray(index, dtype=np.int64)
        for b in self.ids[index]:
            self.p.removeBody(int(b), physicsClientId=self.client)
        keep = np.ones(len(self.ids), bool)
        keep[index] = False
        self.ids, self.radii, self.masses = self.ids[keep], self.radii[keep], self.masses[keep]
        self.active = self.active[keep]
        return len(index)

    def set_active(self, active: np.ndarray) -> None:
        """Simulate only the spheres of the mask ``active``; the others hold still where they are.

        A held sphere is a static body (mass 0): it still supports and stops the moving spheres, but
        it enters neither the contact solver nor the contacts among held spheres, which is where a
        resting bed spends its steps. A sphere let go again starts at rest.
        """
        p, cid = self.p, self.client
        active = np.asarray(active, bool)
        for k in np.flatnonzero(active != self.active):
            b = int(self.ids[k])
            p.resetBaseVelocity(b, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], physicsClientId=cid)
            p.changeDynamics(b, -1, mass=float(self.masses[k]) if active[k] else 0.0, physicsClientId=cid)
        self.active = active.copy()

    # ---- the bucket --------------------------------------------------------------------------------
    def set_bucket(self, pose: BucketPose, *, velocity_m_s=(0.0, 0.0, 0.0),
                   angular_rad_s=(0.0, 0.0, 0.0)) -> None:
        """Place the bucket (lip frame ``pose``) with its velocity for the coming step."""
        p, cid = self.p, self.client
        q = quaternion_wxyz(pose.rotation())
        p.resetBasePositionAndOrientation(self.tool, np.asarray(pose.lip_xyz, float).tolist(),
                                          [q[1], q[2], q[3], q[0]], physicsClientId=cid)
        p.resetBaseVelocity(self.tool, list(map(float, velocity_m_s)), list(map(float, angular_rad_s)),
                            physicsClientId=cid)
        self.pose = pose

    def park_bucket(self) -> None:
        """Move the bucket out of the way, at rest."""
        self.set_bucket(BucketPose(self.park_xyz.copy(), 0.0, 0.0, 0.0))

    def step(self, n: int = 1) -> None:
        for _ in range(int(n)):
            self.p.stepSimulation(physicsClientId=self.client)
            self.time_s += self.dt_s

    def settle(self, *, max_time_s: float, speed_m_s: float = 0.05, check_every: int = 6,
               on_check: Callable[[], None] | None = None, quantile: float = 1.0) -> float:
        """Step until no simulated sphere is faster than ``speed_m_s`` or ``max_time_s`` passed; returns [s].

        With ``quantile`` below 1 the test is on that quantile of the speeds (a few spheres rattling
        on the surface do not hold it up). ``on_check`` runs after every ``check_every`` steps (the
        frame recorder).
        """
        t0 = self.time_s
        while self.time_s - t0 < max_time_s - 1e-9:
            self.step(check_every)
            if on_check is not None:
                on_check()
            v = self.velocities(self.active)
            if not len(v) or float(np.quantile(np.linalg.norm(v, axis=1), quantile)) < speed_m_s:
                break
        return self.time_s - t0

    def close(self) -> None:
        self.p.disconnect(physicsClientId=self.client)
