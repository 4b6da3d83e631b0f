"""Per-sample invariants of the schema, checked on a block of samples (numpy, vectorised).

One implementation serves the writer (which refuses a bad episode before it reaches the store) and
the validator (which re-checks a store chunk by chunk). Each failed rule yields one
:class:`Violation` with its kind, the number of offending samples and the first few sample indices.

Rules (``C`` is the bucket's heaped capacity):

- ``valid``, ``sweep``, ``volume_valid`` in {0, 1};
- ``height``, ``normals``, ``delta_h`` finite on valid cells; ``|delta_h|`` at most 10 m there;
- ``normals`` of unit length (1e-3) pointing up (``n_z > 0``) on valid cells;
- ``dig_depth`` finite and >= 0 everywhere, 0 outside the sweep;
- ``volume`` finite, >= 0, <= 1.5 C where labelled and 0 where ``volume_valid`` is 0;
- each ``action`` row all finite within [-1, 1] or all NaN;
- ``remaining_ratio`` NaN or within [0, 1.01]; ``roi_pose`` finite; ``step`` >= 0.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ACTION_TOL",
    "MAX_TERRAIN_CHANGE_M",
    "NORMAL_TOL",
    "SAMPLE_KINDS",
    "VOLUME_CAPACITY_FACTOR",
    "Violation",
    "check_samples",
    "merge_violations",
]

NORMAL_TOL = 1e-3  # float32 normals from central differences are unit to ~1e-7; allow for rounding
ACTION_TOL = 1e-6
VOLUME_CAPACITY_FACTOR = 1.5  # label noise aside, no scoop carries more than 1.5 x the heaped capacity
# No scoop moves a cell's surface this far: a loader cuts 1-3 m deep under a face of at most ~10 m. A
# larger change is broken data (an MPM map once read -965 m where particles fell through the ground).
MAX_TERRAIN_CHANGE_M = 10.0
MAX_LISTED = 5

# Every kind check_samples reports, with what it means (the validator's corruption table lists them).
SAMPLE_KINDS: dict[str, str] = {
    "valid_not_binary": "valid mask value other than 0 or 1",
    "sweep_not_binary": "sweep mask value other than 0 or 1",
    "volume_valid_not_binary": "volume_valid value other than 0 or 1",
    "height_not_finite": "NaN or inf height on a valid cell",
    "delta_h_not_finite": "NaN or inf terrain change on a valid cell",
    "delta_h_implausible": f"|delta_h| above {MAX_TERRAIN_CHANGE_M:g} m on a valid cell",
    "normals_not_finite": "NaN or inf normal on a valid cell",
    "normals_not_unit": "normal not of unit length",
    "normals_not_up": "normal pointing down (n_z <= 0)",
    "dig_depth_not_finite": "NaN or inf dig depth",
    "dig_depth_negative": "negative dig depth",
    "dig_depth_outside_sweep": "dig depth non-zero outside the sweep",
    "volume_not_finite": "NaN or inf volume",
    "volume_negative": "negative volume",
    "volume_above_capacity": f"volume above {VOLUME_CAPACITY_FACTOR:g} x the bucket capacity",
    "volume_without_label": "non-zero volume where volume_valid is 0",
    "action_out_of_range": "action outside [-1, 1] or partly NaN",
    "remaining_ratio_out_of_range": "remaining_ratio outside [0, 1.01]",
    "roi_pose_not_finite": "NaN or inf ROI pose",
    "step_negative": "negative step index",
}


@dataclass
class Violation:
    """One kind of broken invariant.

    Attributes:
        kind: Short identifier, e.g. ``"height_not_finite"``.
        message: What is wrong, in words; a path in it is relative to the store (whoever reports the
            violation names the store).
        samples: The first few offending sample indices (global store indices).
        count: Number of offending samples (or items) in total.
    """

    kind: str
    message: str
    samples: list[int] = field(default_factory=list)
    count: int = 1

    def __str__(self) -> str:
        where = ""
        if self.samples:
            more = f" (+{self.count - len(self.samples)} more)" if self.count > len(self.samples) else ""
            where = f" at samples {self.samples}{more}"
        return f"[{self.kind}] {self.message}{where}"


def merge_violations(violations: list[Violation]) -> list[Violation]:
    """Combine violations of the same kind (from different blocks): counts add, first indices kept."""
    merged: dict[str, Violation] = {}
    for v in violations:
        m = merged.get(v.kind)
        if m is None:
            merged[v.kind] = Violation(v.kind, v.message, list(v.samples[:MAX_LISTED]), v.count)
        else:
            m.count += v.count
            m.samples = (m.samples + [s for s in v.samples if s not in m.samples])[:MAX_LISTED]
    return list(merged.values())


def _per_sample(bad: np.ndarray) -> np.ndarray:
    """Reduce a boolean array with a leading sample axis to one flag per sample."""
    return bad.reshape(bad.shape[0], -1).any(axis=1) if bad.ndim > 1 else bad


def check_samples(
    arrays: Mapping[str, np.ndarray],
    *,
    bucket_capacity_m3: float | None,
    start: int = 0,
) -> list[Violation]:
    """Check the value invariants of a block of samples; arrays missing from ``arrays`` are skipped.

    Args:
        arrays: Schema arrays of the same samples (leading axis), in their schema dtypes.
        bucket_capacity_m3: C [m^3] for the volume bound, or None when unknown.
        start: Store index of the block's first sample (for the reported indices).
    """
    out: list[Violation] = []

    def flag(kind: str, message: str, bad: np.ndarray) -> None:
        per = _per_sample(np.asarray(bad, dtype=bool))
        idx = np.flatnonzero(per)
        if idx.size:
            out.append(Violation(kind, message, (idx[:MAX_LISTED] + start).tolist(), int(idx.size)))

    valid = arrays.get("valid")
    for name in ("valid", "sweep", "volume_valid"):
        if name in arrays:
            flag(f"{name}_not_binary", f"{name} must be 0 or 1", arrays[name] > 1)
    if valid is not None:
        on = valid == 1
        for name in ("height", "delta_h"):
            if name in arrays:
                flag(
                    f"{name}_not_finite",
                    f"{name} must be finite on valid cells",
                    ~np.isfinite(arrays[name]) & on,
                )
        if "delta_h" in arrays:
            with np.errstate(invalid="ignore"):
                flag(
                    "delta_h_implausible",
                    f"|delta_h| must not exceed {MAX_TERRAIN_CHANGE_M:g} m on valid cells (one scoop)",
                    on & (np.abs(arrays["delta_h"]) > MAX_TERRAIN_CHANGE_M),
                )
        if "normals" in arrays:
            n = arrays["normals"].astype(np.float64)
            on3 = on[:, None]
            flag("normals_not_finite", "normals must be finite on valid cells", ~np.isfinite(n) & on3)
            norm = np.sqrt(np.sum(n * n, axis=1))
            with np.errstate(invalid="ignore"):
                flag(
                    "normals_not_unit",
                    f"normals must have unit length (tolerance {NORMAL_TOL}) on valid cells",
                    on & np.isfinite(norm) & (np.abs(norm - 1.0) > NORMAL_TOL),
                )
                flag(
                    "normals_not_up",
                    "normals must point up (n_z > 0) on valid cells",
                    on & np.isfinite(n[:, 2]) & (n[:, 2] <= 0),
                )
    if "dig_depth" in arrays:
        d = arrays["dig_depth"]
        flag("dig_depth_not_finite", "dig_depth must be finite everywhere (0 where unknown)", ~np.isfinite(d))
        with np.errstate(invalid="ignore"):
            flag("dig_depth_negative", "dig_depth must be >= 0", d < 0)
            if "sweep" in arrays:
                flag(
                    "dig_depth_outside_sweep",
                    "dig_depth must be 0 outside the sweep",
                    (arrays["sweep"] == 0) & (d != 0) & np.isfinite(d),
                )
    if "volume" in arrays:
        v = arrays["volume"].astype(np.float64)
        flag("volume_not_finite", "volume must be finite", ~np.isfinite(v))
        with np.errstate(invalid="ignore"):
            flag("volume_negative", "volume must be >= 0", v < 0)
            if bucket_capacity_m3 is not None:
                bound = VOLUME_CAPACITY_FACTOR * float(bucket_capacity_m3)
                flag(
                    "volume_above_capacity",
                    f"volume must be <= {VOLUME_CAPACITY_FACTOR} x bucket capacity = {bound:.3f} m^3",
                    v > bound,
                )
            if "volume_valid" in arrays:
                flag(
                    "volume_without_label",
                    "volume must be 0 where volume_valid is 0",
                    (arrays["volume_valid"] == 0) & (v != 0),
                )
    if "action" in arrays:
        a = arrays["action"].astype(np.float64)
        all_nan = np.isnan(a).all(axis=1)
        with np.errstate(invalid="ignore"):
            inside = (np.isfinite(a) & (np.abs(a) <= 1.0 + ACTION_TOL)).all(axis=1)
        flag("action_out_of_range", "action must be finite within [-1, 1] (or all NaN)", ~(all_nan | inside))
    if "remaining_ratio" in arrays:
        r = arrays["remaining_ratio"].astype(np.float64)
        with np.errstate(invalid="ignore"):
            flag(
                "remaining_ratio_out_of_range",
                "remaining_ratio must be NaN or within [0, 1.01]",
                ~np.isnan(r) & ~((r >= 0) & (r <= 1.01)),
            )
    if "roi_pose" in arrays:
        flag("roi_pose_not_finite", "roi_pose must be finite", ~np.isfinite(arrays["roi_pose"]))
    if "step" in arrays:
        flag("step_negative", "step must be >= 0", arrays["step"] < 0)
    return out
