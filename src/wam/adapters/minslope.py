"""MinSlope adapter: executed scoops (:class:`wam.datagen.minslope.ScoopResult`) -> schema samples.

The simulator's pre- and post-scoop terrains are exact world height grids (no NaN), its loaded
volume is exact, and its action is the normalized 7-D action, so every array comes from the shared
geometry of :func:`wam.adapters.core.make_samples_batch` (the batched :func:`make_sample`).

A local ROI covers a few hundred of the workspace's 90,000 cells, so right after a scoop both grids
are cut down to the cell window under the ROI (plus a margin, more than bilinear interpolation
reaches): a :class:`ScoopRecord` holds those windows, and an episode of records converts in one
batch. The samples are those of the full grids up to floating-point rounding of the window's origin,
and the same window is used whether a scoop is converted alone or with its episode, so the two
agree bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wam.adapters.core import make_samples_batch
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import RoiFrame, RoiSpec, roi_spec
from wam.geometry.trajectory import BucketTrajectory

__all__ = [
    "MINSLOPE_TAU_H_M",
    "ScoopRecord",
    "episode_samples",
    "record_samples",
    "roi_window",
    "scoop_record",
    "scoop_sample",
]

# Changed-region threshold tau_H of MinSlope [m]: cuts are 0.2-0.55 m deep, while an avalanche's
# far tail changes the surface by millimetres; 2 cm keeps the slide but not the tail.
MINSLOPE_TAU_H_M = 0.02
# Cells kept around the ROI's footprint: bilinear interpolation reads one neighbour each way, and
# the window's frame (the first lip position) is the ROI origin (the cutting-edge keypoints'
# midpoint) only up to rounding.
_WINDOW_MARGIN_CELLS = 3


def roi_window(grid: HeightGrid, frame: RoiFrame, spec: RoiSpec, *,
               margin_cells: int = _WINDOW_MARGIN_CELLS) -> tuple[int, int, int, int]:
    """Cell window ``(i0, i1, j0, j1)`` (half-open) of ``grid`` under the ROI of ``frame``, with margin."""
    c, s = math.cos(frame.heading_rad), math.sin(frame.heading_rad)
    xs = (spec.x_min_m, spec.x_min_m + spec.size_m)
    ys = (spec.y_min_m, spec.y_min_m + spec.size_m)
    wx = [frame.x_m + c * x - s * y for x in xs for y in ys]
    wy = [frame.y_m + s * x + c * y for x in xs for y in ys]
    res = grid.resolution_m
    nx, ny = np.shape(grid.z)
    m = int(margin_cells)
    i0 = max(math.floor((min(wx) - grid.x0_m) / res) - m, 0)
    i1 = min(math.ceil((max(wx) - grid.x0_m) / res) + m, nx)
    j0 = max(math.floor((min(wy) - grid.y0_m) / res) - m, 0)
    j1 = min(math.ceil((max(wy) - grid.y0_m) / res) + m, ny)
    return i0, max(i1, i0 + 1), j0, max(j1, j0 + 1)


def _window(grid: HeightGrid, box: tuple[int, int, int, int]) -> HeightGrid:
    i0, i1, j0, j1 = box
    res = grid.resolution_m
    # A copy: the simulator's terrain changes with the next scoop.
    return HeightGrid(grid.z[i0:i1, j0:j1].copy(), grid.x0_m + i0 * res, grid.y0_m + j0 * res, res)


@dataclass(frozen=True)
class ScoopRecord:
    """What a sample needs of one executed scoop: terrain windows, path, load, action, rho before.

    Attributes:
        pre, post: Terrain before and after the scoop, cut to the ROI's window (local ROIs) or whole.
        trajectory: The executed bucket trajectory (world frame).
        volume_m3: Loaded volume [m^3].
        action: Normalized 7-D action.
        remaining_ratio: Remaining volume ratio before the scoop [-].
    """

    pre: HeightGrid
    post: HeightGrid
    trajectory: BucketTrajectory
    volume_m3: float
    action: np.ndarray
    remaining_ratio: float


def scoop_record(result, *, spec: RoiSpec | str | int = "roi10") -> ScoopRecord:
    """The :class:`ScoopRecord` of an executed scoop (cheap: two small window copies)."""
    spec = roi_spec(spec)
    pre, post = result.pre, result.post
    trajectory = result.plan.trajectory
    same_grid = (np.shape(pre.z) == np.shape(post.z) and (pre.x0_m, pre.y0_m, pre.resolution_m)
                 == (post.x0_m, post.y0_m, post.resolution_m))
    if not spec.world_fixed and same_grid and len(trajectory):
        # The ROI origin is the keypoint midpoint at the first frame, i.e. the first lip position.
        lip = trajectory.lip_xyz[0]
        frame = RoiFrame(float(lip[0]), float(lip[1]), float(trajectory.heading_rad[0]))
        box = roi_window(pre, frame, spec)
        pre, post = _window(pre, box), _window(post, box)
    return ScoopRecord(pre, post, trajectory, float(result.volume_m3), np.asarray(result.plan.action),
                       float(result.remaining_ratio_before))


def record_samples(records: Sequence[ScoopRecord], *, episode: int, first_step: int = 0,
                   bucket: Bucket = DEFAULT_BUCKET,
                   spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """The schema arrays (all but ``split``) of consecutive scoops, sample axis first, in one batch."""
    return make_samples_batch(
        [r.pre for r in records], [r.post for r in records], [r.trajectory for r in records],
        bucket=bucket, spec=spec, volumes_m3=[r.volume_m3 for r in records], volume_valid=True,
        actions=[r.action for r in records], episodes=episode,
        steps=list(range(first_step, first_step + len(records))),
        remaining_ratios=[r.remaining_ratio for r in records],
    )


def scoop_sample(result, *, episode: int, step: int, bucket: Bucket = DEFAULT_BUCKET,
                 spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """The schema arrays (all but ``split``) of one executed MinSlope scoop."""
    batch = record_samples([scoop_record(result, spec=spec)], episode=episode, first_step=step, bucket=bucket,
                           spec=spec)
    return {name: arr[0] for name, arr in batch.items()}


def episode_samples(results: Sequence, *, episode: int, bucket: Bucket = DEFAULT_BUCKET,
                    spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """All scoops of an episode, stacked with the sample axis first (one batch)."""
    return record_samples([scoop_record(r, spec=spec) for r in results], episode=episode, bucket=bucket,
                          spec=spec)
