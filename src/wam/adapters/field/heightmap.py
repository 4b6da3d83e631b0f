"""Keyframe clouds to height maps: world transform, self-filter, ICP alignment, gridding.

Clouds go to the world through the LiDAR extrinsic and the RTK pose at the scan's stamp, or, for a
spinning LiDAR whose cloud carries per-point time, the pose at each point's time (de-skew: the
loader moves during a sweep, 0.3 m in a 0.1 s sweep at 3 m/s). Points on
the loader's own bucket (its box from the kinematic model at that instant, grown by a margin) are
removed. The post-scoop cloud is aligned to the pre-scoop cloud by point-to-plane ICP (open3d) in
the scoop's tip-origin frame (origin at the lip at the first frame, x along the heading), using
only points away from the swept area, since that is where the terrain did not change. Heights are
gridded with grid_map conventions by :func:`wam.geometry.raster.rasterize_points_mean` on a
world-aligned 0.2 m grid; a cell with fewer than ``min_points`` points is NaN, never zero.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np
from llvmlite import ir
from numba.extending import intrinsic

from wam.geometry.grid import GridSpec, HeightGrid
from wam.geometry.raster import rasterize_points_mean

__all__ = [
    "IcpResult",
    "align_post_to_pre",
    "grid_points",
    "keyframe_points",
    "points_to_world",
    "sensor_pose",
    "window_masks",
    "window_spec",
]

# Per-point times of a sweep are grouped to this step so the pose is interpolated once per group
# (500 poses for a 0.1 s sweep) [s]: at 3 m/s and 20 deg/s the grouping moves a point 12 m away at
# most 0.7 mm.
SWEEP_TIME_STEP_S = 2e-4


def points_to_world(
    points: np.ndarray,
    t_s: float | np.ndarray,
    pose_at: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    *,
    extrinsic_rot: np.ndarray,
    extrinsic_xyz: np.ndarray,
) -> np.ndarray:
    """Sensor points ``(N, 3)`` to the world: ``p_w = R(t) (R_e p + x_e) + x(t)``.

    Args:
        t_s: The cloud's time (its stamp) [s], or one time per point (a spinning LiDAR's sweep,
            de-skewed with the pose at each point's time, grouped to :data:`SWEEP_TIME_STEP_S`).
        pose_at: Times ``(M,)`` [s] -> base positions ``(M, 3)`` [m] and rotations ``(M, 3, 3)``
            (base to world).
        extrinsic_rot, extrinsic_xyz: The sensor's pose in the base frame.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim == 0 or not t.size or np.ptp(t) < SWEEP_TIME_STEP_S:
        t_one = float(t) if t.ndim == 0 else float(t.mean()) if t.size else 0.0
        r_sw, offset = sensor_pose(t_one, pose_at, extrinsic_rot=extrinsic_rot, extrinsic_xyz=extrinsic_xyz)
        return points @ r_sw + offset
    base = points @ np.ascontiguousarray(extrinsic_rot.T) + extrinsic_xyz
    t0 = float(t.min())
    groups, inv = np.unique(np.round((t - t0) / SWEEP_TIME_STEP_S).astype(np.int64), return_inverse=True)
    xyz, rot = pose_at(t0 + groups * SWEEP_TIME_STEP_S)
    inv = inv.reshape(-1)
    return np.einsum("nij,nj->ni", rot[inv], base) + xyz[inv]


def sensor_pose(
    t_s: float,
    pose_at: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    *,
    extrinsic_rot: np.ndarray,
    extrinsic_xyz: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The one rotation and offset sensor -> world at ``t_s``: ``p_w = p @ r_sw + offset`` (``r_sw``
    contiguous: matmul's fast path)."""
    xyz, rot = pose_at(np.array([t_s]))
    return np.ascontiguousarray((rot[0] @ extrinsic_rot).T), rot[0] @ extrinsic_xyz + xyz[0]


def keyframe_points(
    points: np.ndarray,
    r_sw: np.ndarray,
    offset: np.ndarray,
    *,
    min_range_m: float,
    max_range_m: float,
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    windows: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """One pass over a cloud taken at one pose (:func:`sensor_pose`): its sensor points ``(N, 3)`` in
    range ``[min_range_m, max_range_m]`` moved to the world ``(M, 3)``, and the masks ``(H, M)`` of
    :func:`window_masks`. The floats are those of ``np.linalg.norm``, ``p @ r_sw + offset`` and
    :func:`window_masks` one after the other."""
    centres, rots, halves = _box_arrays(boxes)
    return _keyframe_points(
        np.ascontiguousarray(points, dtype=np.float64), float(min_range_m), float(max_range_m),
        np.ascontiguousarray(r_sw, dtype=np.float64), np.asarray(offset, dtype=np.float64),
        centres, rots, halves, np.asarray(windows, dtype=np.float64).reshape(-1, 4),
    )


def _box_arrays(boxes):
    centres = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, 3)
    rots = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, 3, 3)
    halves = np.array([b[2] for b in boxes], dtype=np.float64).reshape(-1, 3)
    return centres, rots, halves


def window_masks(
    points: np.ndarray,
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]],
    windows: np.ndarray,
) -> np.ndarray:
    """Masks ``(H, P)`` of the world points ``(P, 3)`` outside every oriented box ``(centre, rotation
    box-to-world, half sizes)`` and inside each plan window ``(x_min, x_max, y_min, y_max)`` of
    ``windows`` ``(H, 4)`` (``x_min <= x < x_max``, the same for y)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    centres, rots, halves = _box_arrays(boxes)
    return _window_masks(pts, centres, rots, halves, np.asarray(windows, dtype=np.float64).reshape(-1, 4))


def window_spec(centre_xy: np.ndarray, *, extent_m: float, resolution_m: float) -> GridSpec:
    """A world-aligned square grid of side ``extent_m`` around ``centre_xy`` (cells on multiples of res)."""
    half = 0.5 * extent_m
    return GridSpec.covering(
        centre_xy[0] - half,
        centre_xy[0] + half - 1e-9,
        centre_xy[1] - half,
        centre_xy[1] + half - 1e-9,
        resolution_m=resolution_m,
    )


def grid_points(points: np.ndarray, spec: GridSpec, *, min_points: int) -> HeightGrid:
    """Mean height per cell of world points; sparse cells are NaN."""
    return rasterize_points_mean(points, spec, min_points=min_points)


@dataclass(frozen=True)
class IcpResult:
    """Rigid transform ``post -> pre`` (4 x 4, world) and the fit's quality."""

    transform: np.ndarray
    fitness: float
    rmse_m: float
    used: bool
    reason: str = ""
    #: RMS point-to-plane distance of the post-scoop points outside the swept area to the pre-scoop
    #: surface, without and with the ICP correction [m] (distances clipped at the correspondence
    #: distance; NaN: not computed).
    residual_before_m: float = float("nan")
    residual_after_m: float = float("nan")


@intrinsic
def _fma(typingctx, a, b, c):  # pragma: no cover - numba
    """``a * b + c`` rounded once (the fused multiply-add of the BLAS kernels)."""
    sig = nb.types.float64(nb.types.float64, nb.types.float64, nb.types.float64)

    def codegen(context, builder, signature, args):
        d = ir.DoubleType()
        fn = builder.module.declare_intrinsic("llvm.fma", [d], ir.FunctionType(d, [d, d, d]))
        return builder.call(fn, args)

    return sig, codegen


@nb.njit(cache=True, nogil=True)
def _tip_points_outside(points, origin, rot, x_min, x_max, half_w):  # pragma: no cover - numba
    """``(points - origin) @ rot`` of the points outside the rectangle ``x_min < x < x_max, |y| <
    half_w`` of that frame, in point order. Each coordinate is rounded as numpy's matmul rounds it
    (OpenBLAS: the first product, then one fused multiply-add per further term): the ICP's input is
    the same floats as numpy's ``(points - origin) @ rot`` and mask."""
    n = points.shape[0]
    out = np.empty((n, 3))
    m = 0
    for i in range(n):
        d0 = points[i, 0] - origin[0]
        d1 = points[i, 1] - origin[1]
        d2 = points[i, 2] - origin[2]
        x = _fma(d2, rot[2, 0], _fma(d1, rot[1, 0], d0 * rot[0, 0]))
        y = _fma(d2, rot[2, 1], _fma(d1, rot[1, 1], d0 * rot[0, 1]))
        if (x > x_min) & (x < x_max) & (abs(y) < half_w):
            continue
        out[m, 0] = x
        out[m, 1] = y
        out[m, 2] = _fma(d2, rot[2, 2], _fma(d1, rot[1, 2], d0 * rot[0, 2]))
        m += 1
    return out[:m]


@nb.njit(cache=True, nogil=True, inline="always")
def _off_boxes(x, y, z, centres, rots, halves):  # pragma: no cover - numba
    """The point is outside every box. Its box coordinates ``(p - centre) @ rot`` are rounded as
    numpy's matmul rounds them (see :func:`_tip_points_outside`)."""
    for b in range(centres.shape[0]):
        d0, d1, d2 = x - centres[b, 0], y - centres[b, 1], z - centres[b, 2]
        if (
            abs(_fma(d2, rots[b, 2, 0], _fma(d1, rots[b, 1, 0], d0 * rots[b, 0, 0]))) <= halves[b, 0]
            and abs(_fma(d2, rots[b, 2, 1], _fma(d1, rots[b, 1, 1], d0 * rots[b, 0, 1]))) <= halves[b, 1]
            and abs(_fma(d2, rots[b, 2, 2], _fma(d1, rots[b, 1, 2], d0 * rots[b, 0, 2]))) <= halves[b, 2]
        ):
            return False
    return True


@nb.njit(cache=True, nogil=True)
def _window_masks(points, centres, rots, halves, windows):  # pragma: no cover - numba
    keep = np.zeros((windows.shape[0], points.shape[0]), np.bool_)
    for i in range(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        if _off_boxes(x, y, z, centres, rots, halves):
            # The window tests as bitwise ands: numba compiles chained comparisons joined by `and`
            # to a loop ten times slower.
            for w in range(windows.shape[0]):
                x0, x1, y0, y1 = windows[w, 0], windows[w, 1], windows[w, 2], windows[w, 3]
                keep[w, i] = (x >= x0) & (x < x1) & (y >= y0) & (y < y1)
    return keep


@nb.njit(cache=True, nogil=True)
def _keyframe_points(points, min_r, max_r, r_sw, off, centres, rots, halves, windows):  # pragma: no cover
    n = points.shape[0]
    world = np.empty((n, 3))
    keep = np.zeros((windows.shape[0], n), np.bool_)
    m = 0
    for i in range(n):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        r = np.sqrt(x * x + y * y + z * z)
        if not (r >= min_r and r <= max_r):
            continue
        wx = _fma(z, r_sw[2, 0], _fma(y, r_sw[1, 0], x * r_sw[0, 0])) + off[0]
        wy = _fma(z, r_sw[2, 1], _fma(y, r_sw[1, 1], x * r_sw[0, 1])) + off[1]
        wz = _fma(z, r_sw[2, 2], _fma(y, r_sw[1, 2], x * r_sw[0, 2])) + off[2]
        world[m, 0], world[m, 1], world[m, 2] = wx, wy, wz
        if _off_boxes(wx, wy, wz, centres, rots, halves):
            for w in range(windows.shape[0]):
                x0, x1, y0, y1 = windows[w, 0], windows[w, 1], windows[w, 2], windows[w, 3]
                keep[w, m] = (wx >= x0) & (wx < x1) & (wy >= y0) & (wy < y1)
        m += 1
    return world[:m], keep[:, :m]


@nb.njit(cache=True, nogil=True)
def _voxel_keys(points, voxel_m):  # pragma: no cover - numba
    """Voxel of every point as one key (``np.floor(p / voxel_m)`` offset to the cloud's lowest voxel,
    row-major over the occupied span) and the number of keys of that span."""
    n = points.shape[0]
    ijk = np.empty((n, 3), np.int64)
    lo = np.full(3, np.iinfo(np.int64).max)
    hi = np.full(3, np.iinfo(np.int64).min)
    for i in range(n):
        for k in range(3):
            v = np.int64(np.floor(points[i, k] / voxel_m))
            ijk[i, k] = v
            lo[k] = min(lo[k], v)
            hi[k] = max(hi[k], v)
    span = hi - lo + 1
    key = np.empty(n, np.int64)
    for i in range(n):
        key[i] = ((ijk[i, 0] - lo[0]) * span[1] + (ijk[i, 1] - lo[1])) * span[2] + (ijk[i, 2] - lo[2])
    return key, span[0] * span[1] * span[2]


@nb.njit(cache=True, nogil=True)
def _dense_means(points, key, cells):  # pragma: no cover - numba
    """Mean point per occupied key in key order; sums in point order (the floats of np.bincount)."""
    counts = np.zeros(cells, np.int64)
    sums = np.zeros((cells, 3))
    for i in range(points.shape[0]):
        c = key[i]
        counts[c] += 1
        for k in range(3):
            sums[c, k] += points[i, k]
    occupied = np.flatnonzero(counts)
    out = np.empty((occupied.size, 3))
    for m in range(occupied.size):
        c = occupied[m]
        for k in range(3):
            out[m, k] = sums[c, k] / counts[c]
    return out


def voxel_means(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel (the mean of its points), in voxel key order: evens out the
    density of near and far scans."""
    if voxel_m <= 0 or not len(points):
        return points
    key, cells = _voxel_keys(np.ascontiguousarray(points, dtype=np.float64), float(voxel_m))
    # A window's voxels fit a dense table (24 m x 24 m x 10 m at 0.3 m: 0.2 M), which spares sorting
    # the keys; a cloud spread far wider takes the sort.
    if cells <= max(4 * len(key), 1 << 20):
        return _dense_means(np.ascontiguousarray(points, dtype=np.float64), key, cells)
    _, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    # bincount sums in point order like np.add.at (the same floats), several times faster.
    out = np.stack([np.bincount(inv, weights=points[:, k], minlength=counts.size) for k in range(3)], axis=1)
    return out / counts[:, None]


def _cloud(points: np.ndarray, voxel_m: float):
    import open3d as o3d  # imported here: it takes seconds and only ICP needs it

    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(voxel_means(points, voxel_m)))


def _plane_residual(source, target, transform: np.ndarray, clip_m: float, tree) -> float:
    """RMS point-to-plane distance of ``source`` moved by ``transform`` to ``target`` (with normals,
    its points in the KD-tree ``tree``), each distance clipped at ``clip_m`` (a point without a near
    neighbour counts as ``clip_m``)."""
    tgt, normals = np.asarray(target.points), np.asarray(target.normals)
    pts = np.asarray(source.points) @ transform[:3, :3].T + transform[:3, 3]
    # Neighbours past the clip count as the clip whoever they are: the search stops short of them
    # (a bound a little past the clip keeps every neighbour the clip keeps).
    dist, idx = tree.query(pts, distance_upper_bound=1.01 * clip_m)
    near = dist <= clip_m
    r = np.full(len(pts), clip_m)
    i = idx[near]
    r[near] = np.minimum(np.abs(np.einsum("ij,ij->i", pts[near] - tgt[i], normals[i])), clip_m)
    return float(np.sqrt(np.mean(r**2)))


def align_post_to_pre(
    pre_world: np.ndarray,
    post_world: np.ndarray,
    *,
    origin_xy: np.ndarray,
    heading_rad: float,
    keep_out: tuple[float, float, float],
    max_distance_m: float,
    voxel_m: float = 0.3,
    max_shift_m: float = 0.5,
    max_turn_rad: float = float(np.deg2rad(2.0)),
    min_gain: float = 0.1,
    min_gain_m: float = 0.002,
) -> IcpResult:
    """Point-to-plane ICP of the post-scoop cloud onto the pre-scoop cloud, in the tip-origin frame.

    A correction is used only if it lowers the residual on the unchanged terrain (outside the swept
    area, where both clouds see the same surface) by at least ``min_gain`` of its value and at least
    ``min_gain_m``: clouds that already match stay as they are, instead of taking a small wrong turn
    that moves the changed cells.

    Args:
        origin_xy, heading_rad: The tip-origin frame (lip at the first frame, approach heading).
        keep_out: ``(x_min, x_max, half_width)`` of the rectangle in that frame around the swept area
            whose points are left out of the fit (the terrain there changed).
        max_distance_m: Correspondence distance.
        max_shift_m, max_turn_rad: A result that moves farther is not trusted (identity is kept).
        min_gain, min_gain_m: Least relative and absolute [m] drop of the residual for the correction
            to be used.
    """
    c, s = np.cos(heading_rad), np.sin(heading_rad)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # tip frame -> world
    origin = np.array([origin_xy[0], origin_xy[1], 0.0])

    def static(p):  # the points outside the keep-out rectangle, in the tip frame
        x_min, x_max, half_w = map(float, keep_out)
        pts = np.ascontiguousarray(p, dtype=np.float64)
        return _tip_points_outside(pts, origin, rot, x_min, x_max, half_w)

    pre_s, post_s = static(pre_world), static(post_world)
    ident = np.eye(4)
    if len(pre_s) < 100 or len(post_s) < 100:
        return IcpResult(ident, 0.0, float("nan"), False, "too few points outside the swept area for ICP")
    target = _cloud(pre_s, voxel_m)
    source = _cloud(post_s, voxel_m)
    import open3d as o3d

    target.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel_m, max_nn=16))
    reg = o3d.pipelines.registration
    result = reg.registration_icp(
        source,
        target,
        max_distance_m,
        ident,
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=20),
    )
    t_tip = np.asarray(result.transformation)
    shift = float(np.linalg.norm(t_tip[:3, 3]))
    turn = float(np.arccos(np.clip((np.trace(t_tip[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)))
    from scipy.spatial import cKDTree

    tree = cKDTree(np.asarray(target.points))
    before = _plane_residual(source, target, ident, max_distance_m, tree)
    after = _plane_residual(source, target, t_tip, max_distance_m, tree)
    fit = dict(fitness=float(result.fitness), rmse_m=float(result.inlier_rmse),
               residual_before_m=before, residual_after_m=after)
    if result.fitness < 0.3 or shift > max_shift_m or turn > max_turn_rad:
        return IcpResult(
            ident,
            used=False,
            reason=f"ICP not trusted (fitness {result.fitness:.2f}, shift {shift:.2f} m, "
            f"turn {np.rad2deg(turn):.1f} deg)",
            **fit,
        )
    if after > before - max(min_gain * before, min_gain_m):
        return IcpResult(
            ident,
            used=False,
            reason=f"ICP not used: it does not improve the fit outside the sweep (residual "
            f"{before:.3f} m -> {after:.3f} m; needs {min_gain:.0%} and {min_gain_m * 1e3:.0f} mm lower)",
            **fit,
        )
    # Back to the world: T_world = R_tw T_tip R_tw^-1 with the tip frame's offset.
    a = np.eye(4)
    a[:3, :3], a[:3, 3] = rot, origin
    t_world = a @ t_tip @ np.linalg.inv(a)
    return IcpResult(t_world, used=True, **fit)


def apply_transform(points: np.ndarray, transform: np.ndarray) -> np.ndarray:
    return points @ np.ascontiguousarray(transform[:3, :3].T) + transform[:3, 3]
