"""Swept-area mask and dig-depth map of a bucket trajectory on an ROI grid.

Following the paper's real-loader pipeline: frames are interpolated at 0.1 m, every grid cell the
bucket's 2-D projected contour touches is swept, and each swept cell's dig depth is its initial
height minus the lowest cutting-edge height over the trajectory, truncated at zero.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit

from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.roi import RoiSpec
from wam.geometry.trajectory import BucketTrajectory

__all__ = ["SWEEP_SPACING_M", "frame_geometry", "sweep_and_dig_depth", "sweep_and_dig_depth_many"]

SWEEP_SPACING_M = 0.1
# Overlap below this (m) counts as touching at a boundary only, not as sweeping the cell: a footprint
# edge lying exactly on a cell edge must not mark the neighbouring cell.
_EPS_M = 1e-7


@njit(cache=True)
def _sweep_kernel(polys, counts, edges, offsets, x_min, y_min, res, n, min_z):
    """Rasterise convex footprints ``polys (F, K, 2)`` of B trajectories (frames ``offsets[b]:offsets[b+1]``).

    For each frame, columns of cells are scanned: the polygon clipped to a column strip is convex, so
    a cell of that column overlaps the polygon iff its y-interval overlaps the clip's y-extent (exact,
    not a centre test). Each covered cell takes the cutting-edge height at the point of the edge
    ``edges[f] = (right xyz, left xyz)`` nearest its centre in plan view (interpolated along the edge,
    so roll tilts it), and ``min_z`` keeps the lowest; cells never covered stay at +inf.
    """
    for b in range(offsets.shape[0] - 1):
        for f in range(offsets[b], offsets[b + 1]):
            p = polys[f]
            k_verts = counts[f]
            xlo = p[0, 0]
            xhi = p[0, 0]
            for k in range(1, k_verts):
                xlo = min(xlo, p[k, 0])
                xhi = max(xhi, p[k, 0])
            i_lo = max(int(np.floor((xlo + _EPS_M - x_min) / res)), 0)
            i_hi = min(int(np.ceil((xhi - _EPS_M - x_min) / res)) - 1, n - 1)
            ax, ay, az = edges[f, 0, 0], edges[f, 0, 1], edges[f, 0, 2]
            ex, ey, ez = edges[f, 1, 0] - ax, edges[f, 1, 1] - ay, edges[f, 1, 2] - az
            elen2 = ex * ex + ey * ey
            for i in range(i_lo, i_hi + 1):
                ca = max(x_min + i * res, xlo)
                cb = min(x_min + (i + 1) * res, xhi)
                if cb - ca <= _EPS_M:
                    continue
                ylo = np.inf
                yhi = -np.inf
                for k in range(k_verts):
                    px, py = p[k, 0], p[k, 1]
                    qx, qy = p[(k + 1) % k_verts, 0], p[(k + 1) % k_verts, 1]
                    if px > qx:
                        px, py, qx, qy = qx, qy, px, py
                    if qx < ca or px > cb:
                        continue
                    if qx - px < 1e-12:  # vertical edge inside the strip
                        ylo = min(ylo, py, qy)
                        yhi = max(yhi, py, qy)
                        continue
                    slope = (qy - py) / (qx - px)
                    xa = max(px, ca)
                    xb = min(qx, cb)
                    ya = py + slope * (xa - px)
                    yb = py + slope * (xb - px)
                    ylo = min(ylo, ya, yb)
                    yhi = max(yhi, ya, yb)
                if yhi - ylo <= _EPS_M:
                    continue
                j_lo = max(int(np.floor((ylo + _EPS_M - y_min) / res)), 0)
                j_hi = min(int(np.ceil((yhi - _EPS_M - y_min) / res)) - 1, n - 1)
                # Edge parameter s of the centre's plan-view projection is linear in j.
                cx = x_min + (i + 0.5) * res
                s0 = 0.5
                ds = 0.0
                if elen2 > 1e-18:
                    s0 = ((cx - ax) * ex + (y_min + (j_lo + 0.5) * res - ay) * ey) / elen2
                    ds = res * ey / elen2
                mz = min_z[b, i]
                for j in range(j_lo, j_hi + 1):
                    sc = min(max(s0 + (j - j_lo) * ds, 0.0), 1.0)
                    z = az + sc * ez
                    if z < mz[j]:
                        mz[j] = z


def frame_geometry(trajectory: BucketTrajectory, bucket: Bucket, *,
                   spacing_m: float = SWEEP_SPACING_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Footprints ``(F', K, 2)``, their corner counts ``(F',)`` and cutting-edge keypoints ``(F', 2, 3)``
    of the frames resampled at ``spacing_m``."""
    poses = trajectory.resampled(spacing_m=spacing_m).poses()
    fp, kp, counts = bucket.footprint_and_keypoints(poses)
    return fp, counts, kp


def sweep_and_dig_depth_many(trajectories_local: Sequence[BucketTrajectory], bucket: Bucket, spec: RoiSpec,
                             heights_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`sweep_and_dig_depth` for B trajectories in one kernel call: ``(B, R, R)`` uint8 and float32."""
    heights = np.asarray(heights_local, dtype=np.float64)
    b = len(trajectories_local)
    if heights.shape != (b, spec.cells, spec.cells):
        raise ValueError(f"heights must have shape {(b, spec.cells, spec.cells)}, got {heights.shape}")
    min_z = np.full((b, spec.cells, spec.cells), np.inf)
    if b:
        # All candidates' frames go through one pose transform, one hull pass and one raster pass.
        frames = [tr.resampled(spacing_m=SWEEP_SPACING_M) for tr in trajectories_local]
        offsets = np.cumsum([0] + [len(f) for f in frames]).astype(np.int64)
        poses = BucketPose(np.concatenate([f.lip_xyz for f in frames]),
                           np.concatenate([f.heading_rad for f in frames]),
                           np.concatenate([f.pitch_rad for f in frames]),
                           np.concatenate([f.roll_rad for f in frames]))
        all_polys, all_edges, corners = bucket.footprint_and_keypoints(poses)
        _sweep_kernel(np.ascontiguousarray(all_polys), corners, all_edges, offsets, float(spec.x_min_m),
                      float(spec.y_min_m), float(spec.resolution_m), spec.cells, min_z)
    covered = min_z < np.inf
    with np.errstate(invalid="ignore"):
        depth = np.where(covered & np.isfinite(heights), np.maximum(heights - min_z, 0.0), 0.0)
    return covered.view(np.uint8), depth.astype(np.float32)


def sweep_and_dig_depth(trajectory_local: BucketTrajectory, bucket: Bucket, spec: RoiSpec,
                        height_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Sweep mask ``(R, R) uint8`` and dig depth ``(R, R) float32`` [m] of one trajectory.

    ``trajectory_local`` and ``height_local`` are in the ROI frame of ``spec`` (see
    :meth:`BucketTrajectory.transformed` and :func:`wam.geometry.roi.resample_to_roi`). Frames are
    resampled at 0.1 m; every cell the bucket footprint overlaps is swept; dig depth is the initial
    height minus the lowest cutting-edge height over the frames covering the cell, >= 0, and 0
    outside the sweep and where the height is NaN.
    """
    sweep, depth = sweep_and_dig_depth_many([trajectory_local], bucket, spec, np.asarray(height_local)[None])
    return sweep[0], depth[0]
