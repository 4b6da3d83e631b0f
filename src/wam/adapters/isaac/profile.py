"""Isaac stage profiles: which prim is the particle set and which the bucket, units and thresholds.

A profile is a YAML mapping overriding any subset of :data:`DEFAULTS`; an unknown key is an error,
so a typo never silently falls back to a default.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wam.errors import InputError

__all__ = ["DEFAULTS", "IsaacProfile", "load_profile"]

DEFAULTS: dict[str, Any] = {
    # Prim path of the particle set; null: the first prim holding physxParticle:simulationPoints,
    # else a UsdGeom.Points' points, else a PointInstancer's positions.
    "particles_prim": None,
    "bucket_prim": "/World/Bucket",  # its local frame is the bucket frame (origin at the lip, x forward)
    "particle_radius_m": None,  # null: half the particle set's widths
    "packing_fraction": None,  # null: the particle prim's wam:packingFraction, else 0.6
    "expect_meters_per_unit": None,  # null: any unit, converted to metres
    "expect_up_axis": None,  # null: Y or Z, converted to Z up
    "grid": {"resolution_m": 0.2, "x0_m": None, "y0_m": None, "nx": None, "ny": None},
    "segmentation": {
        "still_tolerance_m": 1.0e-6,  # the bucket moved less than this between samples: still [m]
        "still_tolerance_rad": 1.0e-6,
        "min_dwell_s": 0.5,  # a still stretch at least this long separates two motions [s]
        "min_cut_depth_m": 0.05,  # a motion is a scoop when the lip goes this far below the surface [m]
    },
    "roi": "roi10",
    "domain": "isaac",
    "tau_h_m": 0.1,
}


@dataclass(frozen=True)
class IsaacProfile:
    particles_prim: str | None
    bucket_prim: str
    particle_radius_m: float | None
    packing_fraction: float | None
    expect_meters_per_unit: float | None
    expect_up_axis: str | None
    grid: dict
    segmentation: dict
    roi: str
    domain: str
    tau_h_m: float
    source: str = "default profile"


def _merge(base: dict, over: dict, source: str, prefix: str = "") -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if key not in base:
            raise InputError(f"{source}: unknown profile key {prefix}{key!r}; known: {', '.join(base)}")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise InputError(f"{source}: profile key {prefix}{key!r} must be a mapping")
            out[key] = _merge(base[key], value, source, f"{prefix}{key}.")
        else:
            out[key] = value
    return out


def load_profile(path: str | Path | None = None) -> IsaacProfile:
    """The default profile, overridden by the YAML file at ``path`` when given."""
    import yaml

    data: dict = {}
    source = "default profile"
    if path is not None:
        source = str(path)
        try:
            data = yaml.safe_load(Path(path).read_text()) or {}
        except (OSError, yaml.YAMLError) as err:
            raise InputError(f"profile {path}: not readable YAML ({err})") from None
        if not isinstance(data, dict):
            raise InputError(f"profile {path}: must be a mapping of keys")
    merged = _merge(DEFAULTS, data, source)
    axis = merged["expect_up_axis"]
    if axis is not None and str(axis).upper() not in ("Y", "Z"):
        raise InputError(f"{source}: expect_up_axis must be Y, Z or null, got {axis!r}")
    return IsaacProfile(**merged, source=source)
