"""Read an Isaac Sim particle stage (usd-core) into world-frame numpy arrays, Z up, metres.

Particles: the profile's prim, else the first prim with ``physxParticle:simulationPoints``, else a
``UsdGeom.Points``' ``points``, else a ``PointInstancer``'s ``positions``; read at every time sample
and moved to the world by ``ComputeLocalToWorldTransform`` at that time. The bucket: the profile's
prim, its world transform at every time sample of its xform ops. ``metersPerUnit`` scales both; a
Y-up stage is turned Z up (world ``x, y, z -> x, -z, y``); the bucket prim's local frame is the
bucket frame (origin at the lip, x forward, y left, z up of the bucket) in any stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.geometry.grid import GridSpec

from .profile import IsaacProfile

__all__ = ["StageData", "read_stage"]

_Y_TO_Z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_ATTRS = ("physxParticle:simulationPoints", "points", "positions")


@dataclass
class StageData:
    """One stage's particles and bucket, in seconds, metres, Z up.

    Attributes:
        source: The stage path (error messages).
        particle_t_s: Times of the particle samples [s], ``(T,)``.
        particles: Particle centres at those times [m], ``(T, N, 3)``.
        radii_m: Particle radii [m], ``(N,)``.
        bucket_t_s: Times of the bucket samples [s], ``(B,)``.
        bucket_lip: Bucket frame origin (the lip) [m], ``(B, 3)``.
        bucket_rot: Bucket-to-world rotations, ``(B, 3, 3)``.
        grid: The map grid of the stage's ``wam:`` attributes, or None.
        packing_fraction: From ``wam:packingFraction``, or None.
        meta: The root layer's custom data (episode id, split, context) when present.
    """

    source: str
    particle_t_s: np.ndarray
    particles: np.ndarray
    radii_m: np.ndarray
    bucket_t_s: np.ndarray
    bucket_lip: np.ndarray
    bucket_rot: np.ndarray
    grid: GridSpec | None = None
    packing_fraction: float | None = None
    meta: dict = field(default_factory=dict)


def _find_particles(stage, profile: IsaacProfile, src: str):
    from pxr import UsdGeom

    if profile.particles_prim is not None:
        prim = stage.GetPrimAtPath(profile.particles_prim)
        if not prim.IsValid():
            raise InputError(f"{src}: no particle prim {profile.particles_prim} "
                             f"(particles_prim in the profile)")
        for name in _ATTRS:
            attr = prim.GetAttribute(name)
            if attr.IsValid() and attr.HasAuthoredValue():
                return prim, attr
        raise InputError(f"{src}: prim {profile.particles_prim} has none of {', '.join(_ATTRS)}")
    prims = list(stage.Traverse())
    for name, kind in ((_ATTRS[0], None), (_ATTRS[1], UsdGeom.Points), (_ATTRS[2], UsdGeom.PointInstancer)):
        for prim in prims:
            if kind is not None and not prim.IsA(kind):
                continue
            attr = prim.GetAttribute(name)
            if attr.IsValid() and attr.HasAuthoredValue():
                return prim, attr
    raise InputError(f"{src}: no particle set (a prim with physxParticle:simulationPoints, a Points' points "
                     f"or a PointInstancer's positions)")


def _world(stage, prim, code: float) -> np.ndarray:
    from pxr import UsdGeom

    cache = UsdGeom.XformCache(code)
    return np.array(cache.GetLocalToWorldTransform(prim), dtype=np.float64)  # row-vector convention


def read_stage(path: str | Path, profile: IsaacProfile) -> StageData:
    """Read one stage; every problem is one :class:`InputError` naming the stage and prim/attribute."""
    from pxr import Usd, UsdGeom

    src = str(path)
    try:
        stage = Usd.Stage.Open(src)
    except Exception as err:  # pxr raises Tf.ErrorException for unreadable layers
        raise InputError(f"{src}: not a readable USD stage ({str(err).strip().splitlines()[-1]})") from None
    if stage is None:
        raise InputError(f"{src}: not a readable USD stage")
    mpu = float(UsdGeom.GetStageMetersPerUnit(stage))
    axis = str(UsdGeom.GetStageUpAxis(stage)).upper()
    if profile.expect_meters_per_unit is not None and not np.isclose(mpu, profile.expect_meters_per_unit):
        raise InputError(f"{src}: metersPerUnit is {mpu:g}, the profile ({profile.source}) expects "
                         f"{profile.expect_meters_per_unit:g}")
    if profile.expect_up_axis is not None and axis != str(profile.expect_up_axis).upper():
        raise InputError(f"{src}: upAxis is {axis}, the profile ({profile.source}) expects "
                         f"{str(profile.expect_up_axis).upper()}")
    to_z = _Y_TO_Z if axis == "Y" else np.eye(3)
    tcps = float(stage.GetTimeCodesPerSecond()) or 24.0

    prim, attr = _find_particles(stage, profile, src)
    where = f"{src}: {prim.GetPath()}.{attr.GetName()}"
    codes = attr.GetTimeSamples()
    if not codes:
        raise InputError(f"{where} has no time samples")
    frames = []
    for code in codes:
        local = np.asarray(attr.Get(code), dtype=np.float64).reshape(-1, 3)
        m = _world(stage, prim, code)
        frames.append(((local @ m[:3, :3] + m[3, :3]) * mpu) @ to_z.T)
    if len({len(f) for f in frames}) != 1 or len(frames[0]) == 0:
        raise InputError(f"{where}: the particle count changes between time samples or is zero")
    particles = np.stack(frames)
    n = particles.shape[1]
    if profile.particle_radius_m is not None:
        radii = np.full(n, float(profile.particle_radius_m))
    else:
        widths = prim.GetAttribute("widths")
        authored = widths.IsValid() and widths.HasAuthoredValue()
        w = np.asarray(widths.Get(), dtype=np.float64).ravel() if authored else np.zeros(0)
        if len(w) not in (1, n):
            raise InputError(f"{src}: {prim.GetPath()}.widths has {len(w)} values for {n} particles; "
                             f"set particle_radius_m in the profile")
        # Widths are in the prim's local units: the world transform's scale applies too.
        scale = float(np.cbrt(abs(np.linalg.det(_world(stage, prim, codes[0])[:3, :3]))))
        radii = np.broadcast_to(0.5 * w * scale * mpu, (n,)).copy()

    bucket = stage.GetPrimAtPath(profile.bucket_prim)
    if not bucket.IsValid():
        raise InputError(f"{src}: no bucket prim {profile.bucket_prim} (bucket_prim in the profile)")
    bcodes = UsdGeom.Xformable(bucket).GetTimeSamples() if bucket.IsA(UsdGeom.Xformable) else []
    if not bcodes:
        raise InputError(f"{src}: {profile.bucket_prim}: its xform ops have no time samples")
    lips, rots = [], []
    for code in bcodes:
        m = _world(stage, bucket, code)
        rot = m[:3, :3].T / np.linalg.norm(m[:3, :3], axis=1)[None, :]  # columns: the bucket's axes
        lips.append(to_z @ (m[3, :3] * mpu))
        rots.append(to_z @ rot)

    grid, phi = None, None
    g_origin, g_shape, g_res = (prim.GetAttribute(k) for k in ("wam:gridOrigin", "wam:gridShape",
                                                              "wam:gridResolution"))
    if g_origin.IsValid() and g_shape.IsValid() and g_res.IsValid():
        (x0, y0), (nx, ny) = g_origin.Get(), g_shape.Get()
        grid = GridSpec(int(nx), int(ny), float(x0), float(y0), float(g_res.Get()))
    a_phi = prim.GetAttribute("wam:packingFraction")
    if a_phi.IsValid() and a_phi.HasAuthoredValue():
        phi = float(a_phi.Get())
    meta = dict(stage.GetRootLayer().customLayerData or {})
    return StageData(src, np.asarray(codes, float) / tcps, particles, radii, np.asarray(bcodes, float) / tcps,
                     np.array(lips), np.array(rots), grid, phi, meta)
