"""The one place a scoop becomes a sample: pre/post height grids + bucket trajectory -> schema arrays.

Every adapter (MinSlope, MPM, DEM, exported simulator files, real-loader logs) calls
:func:`make_sample`; the planner calls :func:`make_inputs_batch` for its candidates, so model inputs
are computed the same way at training and at decision time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from wam.errors import InputError
from wam.geometry.action import ACTION_DIM
from wam.geometry.bucket import DEFAULT_BUCKET, Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.normals import surface_normals
from wam.geometry.roi import RoiFrame, RoiSpec, resample_many, roi_frame_for, roi_spec
from wam.geometry.sweep import sweep_and_dig_depth_many
from wam.geometry.trajectory import BucketTrajectory
from wam.schemas.sample import ARRAYS

__all__ = ["INPUT_KEYS", "SAMPLE_KEYS", "make_inputs", "make_inputs_batch", "make_sample", "stack_samples"]

INPUT_KEYS = ("height", "normals", "sweep", "dig_depth", "valid_pre", "roi_pose")
SAMPLE_KEYS = tuple(name for name in ARRAYS if name != "split")
_DEFAULT_SPEC = roi_spec("roi10")


def _check_grid(grid: HeightGrid, what: str) -> None:
    if not isinstance(grid, HeightGrid):
        raise InputError(f"{what}: expected a HeightGrid, got {type(grid).__name__}")
    if np.ndim(grid.z) != 2:
        raise InputError(f"{what}: heights must be a 2-D array, got shape {np.shape(grid.z)}")
    z = np.asarray(grid.z, dtype=np.float64)
    if np.isinf(z).any():
        raise InputError(f"{what}: heights hold +-inf (use NaN for cells without data)")


def make_inputs_batch(pre: HeightGrid, trajectories: Sequence[BucketTrajectory], *,
                      bucket: Bucket = DEFAULT_BUCKET, spec: RoiSpec | str | int = _DEFAULT_SPEC,
                      frames: Sequence[RoiFrame] | None = None) -> dict[str, np.ndarray]:
    """World-model inputs of B candidate trajectories on one pre-scoop grid, stacked on axis 0.

    Returns ``height (B,R,R) f32`` (NaN where invalid), ``normals (B,3,R,R) f32``, ``sweep (B,R,R) u8``,
    ``dig_depth (B,R,R) f32`` [m], ``valid_pre (B,R,R) u8`` and ``roi_pose (B,3) f32`` (x, y [m],
    heading [rad]). The grid is checked and converted once, and each stage runs as one kernel call
    over all candidates. ``frames`` overrides the ROI frames (default: :func:`roi_frame_for`).
    """
    spec = roi_spec(spec)
    _check_grid(pre, "pre-scoop grid")
    for tr in trajectories:
        tr.validate()
    if frames is None:
        frames = [roi_frame_for(tr, bucket, spec) for tr in trajectories]
    height, valid = resample_many(pre, list(frames), spec)
    normals = surface_normals(height, spec.resolution_m)
    local = [tr.transformed(f) for tr, f in zip(trajectories, frames, strict=True)]
    sweep, dig = sweep_and_dig_depth_many(local, bucket, spec, height)
    # ARCHITECTURE.md: invalid cells hold 0 in sweep and dig depth (the dataset fills them later).
    sweep *= valid
    dig *= valid
    pose = np.array([f.as_array() for f in frames], dtype=np.float32).reshape(-1, 3)
    return {"height": height, "normals": normals, "sweep": sweep, "dig_depth": dig, "valid_pre": valid,
            "roi_pose": pose}


def make_inputs(pre: HeightGrid, trajectory: BucketTrajectory, *, bucket: Bucket = DEFAULT_BUCKET,
                spec: RoiSpec | str | int = _DEFAULT_SPEC) -> dict[str, np.ndarray]:
    """World-model inputs of one trajectory: :func:`make_inputs_batch` without the batch axis."""
    batch = make_inputs_batch(pre, [trajectory], bucket=bucket, spec=spec)
    return {k: v[0] for k, v in batch.items()}


def make_sample(pre: HeightGrid, post: HeightGrid, trajectory: BucketTrajectory, *,
                bucket: Bucket = DEFAULT_BUCKET, spec: RoiSpec | str | int = _DEFAULT_SPEC,
                volume_m3: float | None, volume_valid: bool = True, action: np.ndarray | None = None,
                episode: int, step: int, remaining_ratio: float = float("nan")) -> dict[str, np.ndarray]:
    """One scoop as the per-sample arrays of :data:`wam.schemas.sample.ARRAYS` (all but ``split``).

    ``pre`` and ``post`` are world height grids (NaN where unobserved; they may differ in extent) and
    are resampled in the same ROI frame. ``valid`` is observed before and after; ``height``,
    ``normals`` and ``delta_h`` hold NaN and ``sweep``/``dig_depth`` 0 where it is 0. ``volume_m3`` is
    the loaded volume [m^3] (ignored and stored as 0 when ``volume_valid`` is false); ``action`` the
    normalized 7-D action or None (stored as NaN).
    """
    spec = roi_spec(spec)
    _check_grid(post, "post-scoop grid")
    trajectory.validate()
    frame = roi_frame_for(trajectory, bucket, spec)
    inputs = {k: v[0] for k, v in make_inputs_batch(pre, [trajectory], bucket=bucket, spec=spec,
                                                    frames=[frame]).items()}
    post_h, post_valid = resample_many(post, [frame], spec)
    valid = inputs["valid_pre"] & post_valid[0]
    invalid = valid == 0
    height = np.where(invalid, np.float32(np.nan), inputs["height"])
    normals = np.where(invalid[None], np.float32(np.nan), inputs["normals"])
    delta = np.where(invalid, np.float32(np.nan), post_h[0] - inputs["height"])

    if volume_valid:
        if volume_m3 is None or not np.isfinite(volume_m3) or volume_m3 < 0:
            raise InputError(f"{trajectory.source}: loaded volume must be finite and >= 0, got {volume_m3}")
        volume = float(volume_m3)
    else:
        volume = 0.0
    if action is None:
        act = np.full(ACTION_DIM, np.nan)
    else:
        act = np.asarray(action, dtype=np.float64).reshape(-1)
        if act.shape != (ACTION_DIM,):
            raise InputError(
                f"{trajectory.source}: action must have {ACTION_DIM} components, got shape {np.shape(action)}"
            )
    values = {
        "height": height,
        "normals": normals,
        "sweep": inputs["sweep"] * valid,
        "dig_depth": inputs["dig_depth"] * valid,
        "delta_h": delta,
        "valid": valid,
        "volume": volume,
        "volume_valid": 1 if volume_valid else 0,
        "action": act,
        "episode": int(episode),
        "step": int(step),
        "remaining_ratio": float(remaining_ratio),
        "roi_pose": inputs["roi_pose"],
    }
    return {name: np.asarray(values[name], dtype=ARRAYS[name].dtype) for name in SAMPLE_KEYS}


def stack_samples(samples: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Stack per-sample dicts (from :func:`make_sample`) into arrays with the sample axis first."""
    if not samples:
        raise InputError("stack_samples: no samples to stack")
    keys = list(samples[0])
    for k, s in enumerate(samples):
        if list(s) != keys:
            raise InputError(f"stack_samples: sample {k} has arrays {sorted(s)}, expected {sorted(keys)}")
    return {key: np.stack([np.asarray(s[key]) for s in samples]) for key in keys}
