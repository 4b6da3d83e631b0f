"""wam.geometry: the shared geometry core (numpy/numba, no domain knowledge).

Submodules: ``action`` (7-D action map), ``bucket`` (parametric bucket), ``grid`` (``HeightGrid``),
``trajectory`` (``BucketTrajectory``), ``roi`` (ROI frames and resampling), ``normals``, ``sweep``
(sweep mask and dig depth), ``raster`` (points to heights), ``particles`` (loaded volume).
Import from the submodules; this package only re-exports the most used names.
"""

from __future__ import annotations

from wam.geometry.bucket import DEFAULT_BUCKET, Bucket, BucketPose
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import ROI_PRESETS, RoiFrame, RoiSpec, resample_to_roi, roi_frame_for, roi_spec
from wam.geometry.trajectory import BucketTrajectory

__all__ = [
    "DEFAULT_BUCKET",
    "ROI_PRESETS",
    "Bucket",
    "BucketPose",
    "BucketTrajectory",
    "HeightGrid",
    "RoiFrame",
    "RoiSpec",
    "resample_to_roi",
    "roi_frame_for",
    "roi_spec",
]
