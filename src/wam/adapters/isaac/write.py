"""Write a DEM episode as the USD stage an Isaac Sim particle run leaves on disk.

One layer per episode, Z up, metres. ``/World/Particles`` is a ``UsdGeom.Points`` whose ``points``
are time-sampled (float32, the pile's world frame) and whose ``widths`` are the sphere diameters;
``/World/Bucket`` is an ``Xform`` with time-sampled ``translate`` (the lip) and ``orient`` ops and
the bucket's mesh below it. Per scoop the timeline is: the settled pile with the bucket still at the
path's first pose (``DWELL_S`` before the path), the path's frames (the bucket moving), the pile at
the end of the lift, the bucket still there ``DWELL_S`` longer with the settled pile after the load
left, then a move to the next path's start. The section's map grid and the packing fraction go in
``wam:`` attributes of the particle prim, the episode id and split in the layer's custom data.
The file is written next to its target and renamed: a killed run never leaves half a stage.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from wam.geometry.bucket import Bucket, rotation_matrices
from wam.geometry.grid import GridSpec

__all__ = ["BUCKET_PRIM", "DWELL_S", "PARTICLES_PRIM", "TIME_CODES_PER_SECOND", "write_episode_stage"]

PARTICLES_PRIM = "/World/Particles"
BUCKET_PRIM = "/World/Bucket"
TIME_CODES_PER_SECOND = 60.0
DWELL_S = 1.0  # bucket still before and after each path [s]


def write_episode_stage(path: str | Path, scoops: Sequence[dict], *, radii_m: np.ndarray, grid: GridSpec,
                        packing_fraction: float, bucket: Bucket, episode: int, split: str,
                        context: dict | None = None) -> Path:
    """Write one episode's stage at ``path`` (``.usda`` or ``.usd``/``.usdc``).

    ``scoops`` holds per scoop ``trajectory`` (the bucket's full path, world frame) and ``frames``
    (particle positions ``(N, 3)`` at ``"pre"``, ``"lift"`` and ``"post"``).
    """
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt
    from scipy.spatial.transform import Rotation

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    stage = Usd.Stage.CreateNew(str(tmp))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(TIME_CODES_PER_SECOND)
    world = UsdGeom.Xform.Define(stage, "/World")
    stage.SetDefaultPrim(world.GetPrim())
    pts = UsdGeom.Points.Define(stage, PARTICLES_PRIM)
    pts.CreateWidthsAttr(Vt.FloatArray.FromNumpy((2.0 * np.asarray(radii_m)).astype(np.float32)))
    prim = pts.GetPrim()
    prim.CreateAttribute("wam:gridOrigin", Sdf.ValueTypeNames.Double2).Set(Gf.Vec2d(grid.x0_m, grid.y0_m))
    prim.CreateAttribute("wam:gridShape", Sdf.ValueTypeNames.Int2).Set(Gf.Vec2i(grid.nx, grid.ny))
    prim.CreateAttribute("wam:gridResolution", Sdf.ValueTypeNames.Double).Set(float(grid.resolution_m))
    prim.CreateAttribute("wam:packingFraction", Sdf.ValueTypeNames.Double).Set(float(packing_fraction))
    xf = UsdGeom.Xform.Define(stage, BUCKET_PRIM)
    translate = xf.AddTranslateOp(UsdGeom.XformOp.PrecisionDouble)
    orient = xf.AddOrientOp(UsdGeom.XformOp.PrecisionDouble)
    tm = bucket.mesh()
    mesh = UsdGeom.Mesh.Define(stage, BUCKET_PRIM + "/Mesh")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(tm.vertices, np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(tm.faces), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.asarray(tm.faces, np.int32).ravel()))
    points = pts.GetPointsAttr()
    code = TIME_CODES_PER_SECOND

    def put_bucket(t_s: float, lip: np.ndarray, rot: np.ndarray) -> None:
        x, y, z, w = Rotation.from_matrix(rot).as_quat()
        translate.Set(Gf.Vec3d(*map(float, lip)), t_s * code)
        orient.Set(Gf.Quatd(float(w), float(x), float(y), float(z)), t_s * code)

    def put_points(t_s: float, p: np.ndarray) -> None:
        points.Set(Vt.Vec3fArray.FromNumpy(np.asarray(p, np.float32)), t_s * code)

    t = 0.0
    for sc in scoops:
        tr = sc["trajectory"]
        rot = rotation_matrices(tr.heading_rad, tr.pitch_rad, tr.roll_rad)
        put_points(t, sc["frames"]["pre"])
        put_bucket(t, tr.lip_xyz[0], rot[0])
        start = t + DWELL_S
        rel = tr.t_s - tr.t_s[0]
        for k in range(len(tr)):
            put_bucket(start + rel[k], tr.lip_xyz[k], rot[k])
        end = start + rel[-1]
        put_points(end, sc["frames"]["lift"])
        put_bucket(end + DWELL_S, tr.lip_xyz[-1], rot[-1])
        put_points(end + DWELL_S, sc["frames"]["post"])
        t = end + 2.0 * DWELL_S
    stage.SetStartTimeCode(0.0)
    stage.SetEndTimeCode((t - DWELL_S) * code)
    stage.GetRootLayer().customLayerData = {"wam:episode": int(episode), "wam:split": str(split),
                                            "wam:context": json.dumps(context or {})}
    stage.GetRootLayer().Save()
    os.replace(tmp, path)
    return path
