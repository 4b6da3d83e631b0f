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
from wam.geometry.roi import RoiFrame, RoiSpec, resample_batch, resample_many, roi_frames_for, roi_spec
from wam.geometry.sweep import sweep_and_dig_depth_many
from wam.geometry.trajectory import BucketTrajectory
from wam.schemas.sample import ARRAYS, WRITER_ARRAYS

__all__ = [
    "INPUT_KEYS",
    "SAMPLE_KEYS",
    "make_inputs",
    "make_inputs_batch",
    "make_sample",
    "make_samples_batch",
    "stack_samples",
]

INPUT_KEYS = ("height", "normals", "sweep", "dig_depth", "valid_pre", "roi_pose")
SAMPLE_KEYS = tuple(name for name in ARRAYS if name not in WRITER_ARRAYS)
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
        frames = roi_frames_for(trajectories, bucket, spec)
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
    batch = make_samples_batch(
        [pre], [post], [trajectory], bucket=bucket, spec=spec, volumes_m3=[volume_m3],
        volume_valid=[volume_valid], actions=[action], episodes=[episode], steps=[step],
        remaining_ratios=[remaining_ratio],
    )
    return {name: arr[0] for name, arr in batch.items()}


def make_samples_batch(pres: Sequence[HeightGrid], posts: Sequence[HeightGrid],
                       trajectories: Sequence[BucketTrajectory], *, bucket: Bucket = DEFAULT_BUCKET,
                       spec: RoiSpec | str | int = _DEFAULT_SPEC, volumes_m3: Sequence[float | None],
                       volume_valid: bool | Sequence[bool] = True,
                       actions: Sequence[np.ndarray | None] | np.ndarray | None = None,
                       episodes: int | Sequence[int], steps: Sequence[int],
                       remaining_ratios: Sequence[float] | None = None) -> dict[str, np.ndarray]:
    """B scoops as :func:`make_sample` would convert them one by one, stacked on axis 0 (bit for bit).

    Scoop b is ``pres[b]``, ``posts[b]`` (each pair may have its own extent), ``trajectories[b]``,
    ``volumes_m3[b]`` [m^3] and so on; ``volume_valid`` and ``episodes`` may be one value for all,
    ``actions`` a ``(B, 7)`` array, a list with None entries, or None. Each stage runs once over the
    batch (one resampling kernel per terrain, normals, sweep and dig depth in one call each) instead
    of a hundred small numpy calls per scoop: a dataset converts an episode at a time.
    """
    spec = roi_spec(spec)
    n = len(trajectories)
    if n == 0:
        raise InputError("make_samples_batch: no scoops to convert")
    lengths = {"pres": len(pres), "posts": len(posts), "volumes_m3": len(volumes_m3), "steps": len(steps)}
    for what, size in lengths.items():
        if size != n:
            raise InputError(f"make_samples_batch: {what} has {size} entries for {n} trajectories")
    vvalid = [bool(volume_valid)] * n if np.ndim(volume_valid) == 0 else [bool(v) for v in volume_valid]
    episode_ids = [int(episodes)] * n if np.ndim(episodes) == 0 else [int(e) for e in episodes]
    ratios = [float("nan")] * n if remaining_ratios is None else [float(r) for r in remaining_ratios]
    if actions is None:
        actions = [None] * n
    if len(vvalid) != n or len(episode_ids) != n or len(ratios) != n or len(actions) != n:
        raise InputError(f"make_samples_batch: per-scoop arguments must have {n} entries")
    for grid in pres:
        _check_grid(grid, "pre-scoop grid")
    for grid in posts:
        _check_grid(grid, "post-scoop grid")
    for tr in trajectories:
        tr.validate()

    volume = np.zeros(n)
    act = np.full((n, ACTION_DIM), np.nan)
    for k, tr in enumerate(trajectories):
        if vvalid[k]:
            v = volumes_m3[k]
            if v is None or not np.isfinite(v) or v < 0:
                raise InputError(f"{tr.source}: loaded volume must be finite and >= 0, got {v}")
            volume[k] = float(v)
        if actions[k] is not None:
            a = np.asarray(actions[k], dtype=np.float64).reshape(-1)
            if a.shape != (ACTION_DIM,):
                raise InputError(
                    f"{tr.source}: action must have {ACTION_DIM} components, got shape {np.shape(actions[k])}"
                )
            act[k] = a

    frames = roi_frames_for(trajectories, bucket, spec)
    pre_h, valid_pre = resample_batch(pres, frames, spec)
    post_h, post_valid = resample_batch(posts, frames, spec)
    normals = surface_normals(pre_h, spec.resolution_m)
    local = [tr.transformed(f) for tr, f in zip(trajectories, frames, strict=True)]
    sweep, dig = sweep_and_dig_depth_many(local, bucket, spec, pre_h)
    valid = valid_pre & post_valid
    invalid = valid == 0
    values = {
        "height": np.where(invalid, np.float32(np.nan), pre_h),
        "normals": np.where(invalid[:, None], np.float32(np.nan), normals),
        # ARCHITECTURE.md: invalid cells hold 0 in sweep and dig depth (the dataset fills them later).
        "sweep": sweep * valid,
        "dig_depth": dig * valid,
        "delta_h": np.where(invalid, np.float32(np.nan), post_h - pre_h),
        "valid": valid,
        "volume": volume,
        "volume_valid": np.array(vvalid, dtype=np.uint8),
        "action": act,
        "episode": np.array(episode_ids),
        "step": np.array([int(k) for k in steps]),
        "remaining_ratio": np.array(ratios),
        "roi_pose": np.array([f.as_array() for f in frames], dtype=np.float32).reshape(-1, 3),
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
