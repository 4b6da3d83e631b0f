"""wam.geometry: the shared geometry core (numpy/numba, no domain knowledge).

Submodules: ``action`` (7-D action map), ``rotation`` (the one rotation matrix), ``bucket``
(parametric bucket), ``grid`` (``HeightGrid``), ``trajectory`` (``BucketTrajectory``), ``roi`` (ROI
frames and resampling), ``normals``, ``sweep`` (sweep mask and dig depth), ``edge_strip`` (swept
volume), ``raster`` (points to heights), ``particles`` (loaded volume), ``scoop_path`` (the shared
scoop path), ``admissibility``, ``linkage`` (the loader's boom-bucket linkage, MuJoCo).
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
