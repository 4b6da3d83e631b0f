"""MinSlope adapter: executed scoops (:class:`wam.datagen.minslope.ScoopResult`) -> schema samples.

The simulator's pre- and post-scoop terrains are exact world height grids (no NaN), its loaded
volume is exact, and its action is the normalized 7-D action, so every array comes from the shared
geometry of :func:`wam.adapters.core.make_sample`.

A local ROI covers a few hundred of the workspace's 90,000 cells, so both grids are first cut down
to the cell window under the ROI (plus a margin of two cells, more than bilinear interpolation
reaches): the samples are those of the full grids up to floating-point rounding of the window's
origin, and the grid checks and copies of :func:`make_sample` touch the window only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from wam.adapters.core import make_sample, stack_samples
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import RoiFrame, RoiSpec, roi_frame_for, roi_spec

__all__ = ["MINSLOPE_TAU_H_M", "episode_samples", "roi_window", "scoop_sample"]

# Changed-region threshold tau_H of MinSlope [m]: cuts are 0.2-0.55 m deep, while an avalanche's
# far tail changes the surface by millimetres; 2 cm keeps the slide but not the tail.
MINSLOPE_TAU_H_M = 0.02
# Cells kept around the ROI's footprint: bilinear interpolation reads one neighbour each way.
_WINDOW_MARGIN_CELLS = 2


def roi_window(grid: HeightGrid, frame: RoiFrame, spec: RoiSpec) -> tuple[int, int, int, int]:
    """Cell window ``(i0, i1, j0, j1)`` (half-open) of ``grid`` under the ROI of ``frame``, with margin."""
    xs = (spec.x_min_m, spec.x_min_m + spec.size_m)
    ys = (spec.y_min_m, spec.y_min_m + spec.size_m)
    corners = frame.to_world(np.array([[x, y] for x in xs for y in ys]))
    res = grid.resolution_m
    nx, ny = np.shape(grid.z)
    m = _WINDOW_MARGIN_CELLS
    i0 = max(math.floor((corners[:, 0].min() - grid.x0_m) / res) - m, 0)
    i1 = min(math.ceil((corners[:, 0].max() - grid.x0_m) / res) + m, nx)
    j0 = max(math.floor((corners[:, 1].min() - grid.y0_m) / res) - m, 0)
    j1 = min(math.ceil((corners[:, 1].max() - grid.y0_m) / res) + m, ny)
    return i0, max(i1, i0 + 1), j0, max(j1, j0 + 1)


def _window(grid: HeightGrid, box: tuple[int, int, int, int]) -> HeightGrid:
    i0, i1, j0, j1 = box
    res = grid.resolution_m
    return HeightGrid(grid.z[i0:i1, j0:j1], grid.x0_m + i0 * res, grid.y0_m + j0 * res, res)


def scoop_sample(result, *, episode: int, step: int, bucket: Bucket = DEFAULT_BUCKET,
                 spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """The schema arrays (all but ``split``) of one executed MinSlope scoop."""
    spec = roi_spec(spec)
    pre, post = result.pre, result.post
    trajectory = result.plan.trajectory
    same_grid = (np.shape(pre.z) == np.shape(post.z) and (pre.x0_m, pre.y0_m, pre.resolution_m)
                 == (post.x0_m, post.y0_m, post.resolution_m))
    if not spec.world_fixed and same_grid:
        box = roi_window(pre, roi_frame_for(trajectory, bucket, spec), spec)
        pre, post = _window(pre, box), _window(post, box)
    return make_sample(
        pre, post, trajectory, bucket=bucket, spec=spec,
        volume_m3=float(result.volume_m3), volume_valid=True, action=result.plan.action,
        episode=episode, step=step, remaining_ratio=float(result.remaining_ratio_before),
    )


def episode_samples(results: Sequence, *, episode: int, bucket: Bucket = DEFAULT_BUCKET,
                    spec: RoiSpec | str | int = "roi10") -> dict[str, np.ndarray]:
    """All scoops of an episode, stacked with the sample axis first."""
    return stack_samples([scoop_sample(r, episode=episode, step=k, bucket=bucket, spec=spec)
                          for k, r in enumerate(results)])
