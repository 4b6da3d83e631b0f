"""Regions of interest: the grid a sample lives on, the frame it is expressed in, and resampling into it.

A local ROI is centred laterally on the scoop and starts 1 m behind the cutting edge: x in
``[x_min, x_min + L]`` (x_min = -1 m), y in ``[-L/2, L/2]`` of the ROI frame, whose origin is the
midpoint of the two lower cutting-edge keypoints at the first frame and whose x axis is the approach
heading. Global-60 is world-fixed over the MinSlope workspace Omega = [0, 60]^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from wam.errors import InputError
from wam.geometry.bucket import Bucket, BucketPose
from wam.geometry.grid import HeightGrid
from wam.geometry.trajectory import BucketTrajectory

__all__ = [
    "ROI_PRESETS",
    "WORLD_FRAME",
    "RoiFrame",
    "RoiSpec",
    "resample_batch",
    "resample_many",
    "resample_to_roi",
    "resample_to_world",
    "roi_frame_for",
    "roi_frames_for",
    "roi_spec",
]

LOCAL_X_MIN_M = -1.0


@dataclass(frozen=True)
class RoiSpec:
    """An R x R grid of cells in an ROI frame.

    Attributes:
        cells: R, cells per side.
        resolution_m: Cell edge length [m].
        x_min_m: Lower x edge of the grid in the ROI frame [m] (default -1 m for local ROIs).
        y_min_m: Lower y edge of the grid in the ROI frame [m] (default -R res / 2 for local ROIs).
        world_fixed: The ROI frame is the world frame itself (Global-60), not the scoop's frame.
    """

    cells: int
    resolution_m: float = 0.2
    x_min_m: float | None = None
    y_min_m: float | None = None
    world_fixed: bool = False

    def __post_init__(self):
        if int(self.cells) != self.cells or self.cells < 1:
            raise ValueError(f"cells must be a positive integer, got {self.cells}")
        if not self.resolution_m > 0:
            raise ValueError(f"resolution_m must be positive, got {self.resolution_m}")
        object.__setattr__(self, "cells", int(self.cells))
        if self.x_min_m is None:
            object.__setattr__(self, "x_min_m", 0.0 if self.world_fixed else LOCAL_X_MIN_M)
        if self.y_min_m is None:
            object.__setattr__(self, "y_min_m", 0.0 if self.world_fixed else -0.5 * self.size_m)

    @property
    def size_m(self) -> float:
        """Edge length L of the ROI [m]."""
        return self.cells * self.resolution_m

    @property
    def shape(self) -> tuple[int, int]:
        return (self.cells, self.cells)

    def cell_centers_local(self) -> tuple[np.ndarray, np.ndarray]:
        """1-D x and y coordinates of the cell centres in the ROI frame [m]."""
        c = (np.arange(self.cells) + 0.5) * self.resolution_m
        return self.x_min_m + c, self.y_min_m + c

    def as_grid(self, z: np.ndarray) -> HeightGrid:
        """Wrap ROI-frame values ``(R, R)`` as a :class:`HeightGrid` in the ROI frame."""
        return HeightGrid(z, float(self.x_min_m), float(self.y_min_m), self.resolution_m)


ROI_PRESETS: dict[str, RoiSpec] = {
    "roi5": RoiSpec(25),
    "roi10": RoiSpec(50),
    "global60": RoiSpec(300, world_fixed=True),
}


def roi_spec(name_or_cells: str | int | RoiSpec) -> RoiSpec:
    """An :class:`RoiSpec` from a preset name (``roi5``, ``roi10``, ``global60``) or a cell count.

    A cell count of 300 gives the world-fixed Global-60; any other count a local ROI at 0.2 m.
    """
    if isinstance(name_or_cells, RoiSpec):
        return name_or_cells
    if isinstance(name_or_cells, str):
        key = name_or_cells.strip().lower().replace("-", "").replace("_", "")
        if key in ROI_PRESETS:
            return ROI_PRESETS[key]
        if key.isdigit():
            return roi_spec(int(key))
        raise InputError(
            f"unknown ROI {name_or_cells!r}: choose one of {', '.join(ROI_PRESETS)} or a cell count"
        )
    cells = int(name_or_cells)
    for spec in ROI_PRESETS.values():
        if spec.cells == cells:
            return spec
    return RoiSpec(cells)


@dataclass(frozen=True)
class RoiFrame:
    """A horizontal frame: origin ``(x_m, y_m)`` in the world, x axis at ``heading_rad`` from world x."""

    x_m: float = 0.0
    y_m: float = 0.0
    heading_rad: float = 0.0

    def as_array(self) -> np.ndarray:
        """``[x_m, y_m, heading_rad]`` (the sample's ``roi_pose``)."""
        return np.array([self.x_m, self.y_m, self.heading_rad])

    def to_local(self, xy: np.ndarray) -> np.ndarray:
        """World points ``(..., 2)`` into this frame."""
        xy = np.asarray(xy, dtype=float)
        c, s = np.cos(self.heading_rad), np.sin(self.heading_rad)
        dx, dy = xy[..., 0] - self.x_m, xy[..., 1] - self.y_m
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def to_world(self, xy: np.ndarray) -> np.ndarray:
        """Points ``(..., 2)`` of this frame into the world."""
        xy = np.asarray(xy, dtype=float)
        c, s = np.cos(self.heading_rad), np.sin(self.heading_rad)
        x, y = xy[..., 0], xy[..., 1]
        return np.stack([self.x_m + c * x - s * y, self.y_m + s * x + c * y], axis=-1)

    def cell_centers_world(self, spec: RoiSpec) -> np.ndarray:
        """World xy of every ROI cell centre, shape ``(R, R, 2)`` indexed ``[i (x), j (y)]``."""
        xs, ys = spec.cell_centers_local()
        local = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1)
        return self.to_world(local)


WORLD_FRAME = RoiFrame(0.0, 0.0, 0.0)


def roi_frame_for(trajectory: BucketTrajectory, bucket: Bucket, spec: RoiSpec) -> RoiFrame:
    """The ROI frame of a scoop: keypoint midpoint at the first frame, x along the first heading.

    World-fixed specs (Global-60) use the world frame.
    """
    return roi_frames_for([trajectory], bucket, spec)[0]


def roi_frames_for(trajectories: Sequence[BucketTrajectory], bucket: Bucket, spec: RoiSpec) -> list[RoiFrame]:
    """:func:`roi_frame_for` of B trajectories, with one keypoint transform for all first frames."""
    if spec.world_fixed:
        return [WORLD_FRAME] * len(trajectories)
    for tr in trajectories:
        if len(tr) == 0:
            raise InputError(f"{tr.source}: empty trajectory has no ROI frame")
    if not trajectories:
        return []
    first = BucketPose(np.array([tr.lip_xyz[0] for tr in trajectories], dtype=np.float64),
                       np.array([tr.heading_rad[0] for tr in trajectories], dtype=np.float64),
                       np.array([tr.pitch_rad[0] for tr in trajectories], dtype=np.float64),
                       np.array([tr.roll_rad[0] for tr in trajectories], dtype=np.float64))
    mid = bucket.edge_keypoints(first).mean(axis=1)
    return [RoiFrame(float(m[0]), float(m[1]), float(tr.heading_rad[0]))
            for m, tr in zip(mid.tolist(), trajectories, strict=True)]


@njit(cache=True)
def _bilinear_frame(z, x0, y0, res, c, s, ox, oy, xs, ys, out_h, out_v):
    """Bilinear samples ``(R, R)`` of ``z`` at the rotated ROI cell centres of one frame (numba kernel).

    The frame maps local (x, y) to world ``(ox + c x - s y, oy + s x + c y)``. A point is valid if it
    lies inside the grid's extent and every neighbour with a non-zero weight is finite; within the
    outer half cell the index is clamped to the border centres. Every resampling path calls this one
    kernel, so a sample does not depend on how it was batched.
    """
    nx, ny = z.shape
    eps = 1e-9
    for i in range(xs.shape[0]):
        for j in range(ys.shape[0]):
            wx = ox + c * xs[i] - s * ys[j]
            wy = oy + s * xs[i] + c * ys[j]
            fi = (wx - x0) / res - 0.5
            fj = (wy - y0) / res - 0.5
            if fi < -0.5 - eps or fi > nx - 0.5 + eps or fj < -0.5 - eps or fj > ny - 0.5 + eps:
                out_h[i, j] = np.nan
                out_v[i, j] = 0
                continue
            fi = min(max(fi, 0.0), nx - 1.0)
            fj = min(max(fj, 0.0), ny - 1.0)
            i0 = min(int(np.floor(fi)), nx - 1)
            j0 = min(int(np.floor(fj)), ny - 1)
            ax = fi - i0
            ay = fj - j0
            i1 = min(i0 + 1, nx - 1)
            j1 = min(j0 + 1, ny - 1)
            acc = 0.0
            ok = True
            for di in range(2):
                wi = 1.0 - ax if di == 0 else ax
                if wi <= eps:
                    continue
                ii = i0 if di == 0 else i1
                for dj in range(2):
                    wj = 1.0 - ay if dj == 0 else ay
                    if wj <= eps:
                        continue
                    v = z[ii, j0 if dj == 0 else j1]
                    if not np.isfinite(v):
                        ok = False
                    acc += wi * wj * v
            if ok:
                out_h[i, j] = acc
                out_v[i, j] = 1
            else:
                out_h[i, j] = np.nan
                out_v[i, j] = 0


@njit(cache=True)
def _bilinear_many(z, x0, y0, res, c, s, ox, oy, xs, ys, out_h, out_v):
    """:func:`_bilinear_frame` for B frames on one grid."""
    for b in range(ox.shape[0]):
        _bilinear_frame(z, x0, y0, res, c[b], s[b], ox[b], oy[b], xs, ys, out_h[b], out_v[b])


@njit(cache=True)
def _bilinear_packed(zflat, offsets, nxs, nys, x0s, y0s, res, c, s, ox, oy, xs, ys, out_h, out_v):
    """:func:`_bilinear_frame` for B frames, frame b on its own grid ``zflat[offsets[b]:...]``."""
    for b in range(ox.shape[0]):
        z = zflat[offsets[b]:offsets[b] + nxs[b] * nys[b]].reshape((nxs[b], nys[b]))
        _bilinear_frame(z, x0s[b], y0s[b], res[b], c[b], s[b], ox[b], oy[b], xs, ys, out_h[b], out_v[b])


def _frame_table(frames: Sequence[RoiFrame]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # Scalar math.cos per frame: the same value whatever the batch (a vectorised cos may take
    # another code path for another array length).
    ox = np.array([f.x_m for f in frames], dtype=np.float64)
    oy = np.array([f.y_m for f in frames], dtype=np.float64)
    c = np.array([math.cos(f.heading_rad) for f in frames], dtype=np.float64)
    s = np.array([math.sin(f.heading_rad) for f in frames], dtype=np.float64)
    return c, s, ox, oy


def _check_grid(grid: HeightGrid) -> np.ndarray:
    z = np.asarray(grid.z)
    if z.ndim != 2 or min(z.shape) < 1:
        raise InputError(f"height grid must be a non-empty 2-D array, got shape {z.shape}")
    if not grid.resolution_m > 0:
        raise InputError(f"height grid resolution must be positive, got {grid.resolution_m}")
    return np.ascontiguousarray(z, dtype=np.float64)


def resample_many(grid: HeightGrid, frames: list[RoiFrame], spec: RoiSpec) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resample_to_roi` for B frames at once: heights ``(B, R, R)`` float32, valid uint8."""
    z = _check_grid(grid)
    c, s, ox, oy = _frame_table(frames)
    xs, ys = spec.cell_centers_local()
    n = ox.shape[0]
    out_h = np.empty((n, spec.cells, spec.cells), dtype=np.float32)
    out_v = np.empty((n, spec.cells, spec.cells), dtype=np.uint8)
    _bilinear_many(z, float(grid.x0_m), float(grid.y0_m), float(grid.resolution_m), c, s, ox, oy, xs, ys,
                   out_h, out_v)
    return out_h, out_v


def resample_batch(grids: Sequence[HeightGrid], frames: Sequence[RoiFrame],
                   spec: RoiSpec) -> tuple[np.ndarray, np.ndarray]:
    """:func:`resample_to_roi` of grid b in frame b, for B pairs in one kernel call.

    Returns heights ``(B, R, R)`` float32 (NaN where invalid) and valid ``(B, R, R)`` uint8, equal
    bit for bit to B calls of :func:`resample_to_roi`. The grids may differ in extent.
    """
    if len(grids) != len(frames):
        raise InputError(f"resample_batch: {len(grids)} grids but {len(frames)} frames")
    zs = [_check_grid(g) for g in grids]
    n = len(zs)
    shapes = np.array([z.shape for z in zs], dtype=np.int64).reshape(n, 2)
    sizes = shapes[:, 0] * shapes[:, 1]
    offsets = np.zeros(n, dtype=np.int64)
    np.cumsum(sizes[:-1], out=offsets[1:])
    zflat = np.concatenate([z.ravel() for z in zs]) if n else np.zeros(0)
    x0s = np.array([g.x0_m for g in grids], dtype=np.float64)
    y0s = np.array([g.y0_m for g in grids], dtype=np.float64)
    res = np.array([g.resolution_m for g in grids], dtype=np.float64)
    c, s, ox, oy = _frame_table(frames)
    xs, ys = spec.cell_centers_local()
    out_h = np.empty((n, spec.cells, spec.cells), dtype=np.float32)
    out_v = np.empty((n, spec.cells, spec.cells), dtype=np.uint8)
    _bilinear_packed(zflat, offsets, shapes[:, 0].copy(), shapes[:, 1].copy(), x0s, y0s, res, c, s, ox, oy,
                     xs, ys, out_h, out_v)
    return out_h, out_v


def resample_to_roi(grid: HeightGrid, frame: RoiFrame, spec: RoiSpec) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear resampling of a world height grid onto the ROI cell centres of ``frame``.

    Returns ``height (R, R) float32`` (NaN where invalid) and ``valid (R, R) uint8``. A cell is
    invalid when its centre falls outside the grid or a neighbour it interpolates from is NaN: no
    data never becomes zero.
    """
    h, v = resample_many(grid, [frame], spec)
    return h[0], v[0]



def resample_to_world(values: np.ndarray, frame: RoiFrame, spec: RoiSpec, grid: HeightGrid) -> np.ndarray:
    """ROI-frame values ``(R, R)`` (a predicted delta_h, say) bilinearly resampled onto ``grid``'s cells.

    The inverse of :func:`resample_to_roi`: every world cell whose centre falls inside the ROI (and
    whose interpolation neighbours are finite) gets a value, every other cell NaN. Returns
    ``(nx, ny)`` float64 on ``grid``'s cells; ``grid.z`` is read only for its shape. The same
    bilinear kernel runs with the roles of the two frames swapped (world cell centres expressed in
    the ROI frame), over the bounding box of the ROI only.
    """
    v = np.ascontiguousarray(values, dtype=np.float64)
    if v.shape != spec.shape:
        raise InputError(f"resample_to_world: values have shape {v.shape}, the ROI is {spec.shape}")
    nx, ny = np.shape(grid.z)
    res = float(grid.resolution_m)
    out = np.full((nx, ny), np.nan)
    corners = np.array([[spec.x_min_m, spec.y_min_m], [spec.x_min_m + spec.size_m, spec.y_min_m],
                        [spec.x_min_m, spec.y_min_m + spec.size_m],
                        [spec.x_min_m + spec.size_m, spec.y_min_m + spec.size_m]])
    world = frame.to_world(corners)
    lo = np.floor((world.min(axis=0) - (grid.x0_m, grid.y0_m)) / res).astype(int)
    hi = np.ceil((world.max(axis=0) - (grid.x0_m, grid.y0_m)) / res).astype(int)
    i0, j0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    i1, j1 = min(int(hi[0]), nx), min(int(hi[1]), ny)
    if i0 >= i1 or j0 >= j1:
        return out
    xs = grid.x0_m + (np.arange(i0, i1) + 0.5) * res
    ys = grid.y0_m + (np.arange(j0, j1) + 0.5) * res
    # local = R(-heading) (world - origin) = o' + R' world with R' the rotation by -heading.
    c, s = math.cos(frame.heading_rad), math.sin(frame.heading_rad)
    ox, oy = -(c * frame.x_m + s * frame.y_m), s * frame.x_m - c * frame.y_m
    box = np.empty((i1 - i0, j1 - j0))
    valid = np.empty((i1 - i0, j1 - j0), dtype=np.uint8)
    _bilinear_frame(v, float(spec.x_min_m), float(spec.y_min_m), float(spec.resolution_m), c, -s, ox, oy,
                    xs, ys, box, valid)
    out[i0:i1, j0:j1] = box
    return out
