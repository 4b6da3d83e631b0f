"""Chrono profiles: which files of a Chrono output folder are which, their units and axes, the thresholds.

A profile is a YAML file (``default_profile.yaml`` beside this module documents every key); a user
profile overrides any subset of it, and an unknown key or unit is an error naming the file.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from wam.adapters.field.profile import _merge, _read_yaml
from wam.errors import InputError
from wam.geometry.bucket import rotation_matrices

from .formats import FORMATS

__all__ = ["LENGTH_UNITS", "SURFACES", "ChronoProfile", "default_profile_path", "load_profile"]

# What a height map holds: the spheres' bank volume (closes on the loaded volume) or their top surface.
SURFACES = ("bank_volume", "top")

LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}


def default_profile_path() -> Path:
    """Path of the default Chrono profile shipped with wam."""
    return Path(str(resources.files("wam.adapters.chrono").joinpath("default_profile.yaml")))


@dataclass(frozen=True)
class ChronoProfile:
    """A parsed Chrono profile (lengths in the file units are scaled by ``length_scale`` to metres)."""

    pattern: str
    format: str
    radius: float
    clump_templates: dict[int, np.ndarray]
    tool_source: str
    mesh_pattern: str
    reference_mesh: str | None
    pose_log: str
    tool_to_bucket: np.ndarray  # 4x4, the bucket frame in the tool body frame [m]
    frame_dt_s: float
    length_scale: float
    up_axis: str
    packing_fraction: float
    tau_h_m: float
    roi: str
    still_speed_mps: float
    dwell_s: float
    max_step_m: float
    cut_depth_m: float
    curl_rate_radps: float
    min_curl_rad: float
    lift_speed_mps: float
    resolution_m: float
    bounds_m: tuple[float, float, float, float] | None
    tool_margin_m: float
    empty_is_ground: bool
    surface: str  # one of SURFACES
    source: str = "<default profile>"
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def to_world(self, points: np.ndarray) -> np.ndarray:
        """Points in the files' units and axes -> world metres, z up."""
        p = np.asarray(points, float) * self.length_scale
        if self.up_axis == "y":
            p = np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)
        return p

    def rotation_to_world(self, rot: np.ndarray) -> np.ndarray:
        """Rotation matrices ``(..., 3, 3)`` of the files' axes -> world axes."""
        if self.up_axis == "z":
            return rot
        a = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        return a @ rot


def _num(d: dict, key: str, source: str, section: str, *, positive: bool = False,
         non_negative: bool = False) -> float:
    v = d.get(key)
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise InputError(f"chrono profile {source}: {section}.{key} must be a finite number, got {v!r}")
    if (positive and v <= 0) or (non_negative and v < 0):
        raise InputError(f"chrono profile {source}: {section}.{key} must be "
                         f"{'positive' if positive else '>= 0'}, got {v!r}")
    return float(v)


def _str(d: dict, key: str, source: str, section: str, choices=None) -> str:
    v = d.get(key)
    if not isinstance(v, str) or not v:
        raise InputError(f"chrono profile {source}: {section}.{key} must be a string, got {v!r}")
    if choices is not None and v not in choices:
        raise InputError(f"chrono profile {source}: {section}.{key}: unknown value {v!r} "
                         f"(one of {', '.join(choices)})")
    return v


def _parse(data: dict[str, Any], source: str) -> ChronoProfile:
    p, t, s, h = data["particles"], data["tool"], data["segmentation"], data["heightmap"]
    units = data["units"]
    unit = units.get("length")
    if unit not in LENGTH_UNITS:
        raise InputError(f"chrono profile {source}: unknown length unit {unit!r} (one of "
                         f"{', '.join(LENGTH_UNITS)})")
    scale = LENGTH_UNITS[unit]
    templates = {}
    raw_t = p.get("clump_templates") or {}
    if not isinstance(raw_t, dict):
        raise InputError(f"chrono profile {source}: particles.clump_templates must map clump_type to spheres")
    for kind, spheres in raw_t.items():
        arr = np.asarray(spheres, dtype=float) if isinstance(spheres, list) else np.zeros((0,))
        if arr.ndim != 2 or arr.shape[1] != 4 or len(arr) == 0 or np.any(arr[:, 3] <= 0):
            raise InputError(f"chrono profile {source}: particles.clump_templates.{kind} must be a list of "
                             f"[dx, dy, dz, r] with r > 0")
        try:
            templates[int(kind)] = arr
        except ValueError:
            raise InputError(f"chrono profile {source}: clump_type {kind!r} is not an integer") from None
    tb = t["to_bucket"]
    xyz, rpy = tb.get("xyz"), tb.get("rpy_deg")
    if (not isinstance(xyz, list) or len(xyz) != 3 or not isinstance(rpy, list) or len(rpy) != 3
            or not all(isinstance(v, int | float) for v in xyz + rpy)):
        raise InputError(f"chrono profile {source}: tool.to_bucket needs xyz and rpy_deg, three numbers each")
    tf = np.eye(4)
    roll, pitch, yaw = np.radians(rpy)
    tf[:3, :3] = rotation_matrices(yaw, pitch, roll)
    tf[:3, 3] = np.asarray(xyz, float) * scale
    bounds = h.get("bounds_m")
    if bounds is not None:
        if (not isinstance(bounds, list) or len(bounds) != 4
                or not all(isinstance(v, int | float) for v in bounds)
                or not (bounds[2] > bounds[0] and bounds[3] > bounds[1])):
            raise InputError(f"chrono profile {source}: heightmap.bounds_m must be [x0, y0, x1, y1] with "
                             f"x1 > x0 and y1 > y0, got {bounds!r}")
        bounds = tuple(float(v) for v in bounds)
    ref = t.get("reference_mesh")
    if ref is not None and not isinstance(ref, str):
        raise InputError(f"chrono profile {source}: tool.reference_mesh must be a path or null")
    phi = _num(data, "packing_fraction", source, "profile", positive=True)
    if phi > 1:
        raise InputError(f"chrono profile {source}: packing_fraction must be in (0, 1], got {phi}")
    if not isinstance(h.get("empty_is_ground"), bool):
        raise InputError(f"chrono profile {source}: heightmap.empty_is_ground must be true or false")
    if not isinstance(data.get("roi"), str):
        raise InputError(f"chrono profile {source}: roi must be the name of an ROI spec")
    return ChronoProfile(
        pattern=_str(p, "pattern", source, "particles"),
        format=_str(p, "format", source, "particles", ("auto", *FORMATS)),
        radius=_num(p, "radius", source, "particles", positive=True),
        clump_templates=templates,
        tool_source=_str(t, "source", source, "tool", ("mesh", "pose_log")),
        mesh_pattern=_str(t, "mesh_pattern", source, "tool"),
        reference_mesh=ref,
        pose_log=_str(t, "pose_log", source, "tool"),
        tool_to_bucket=tf,
        frame_dt_s=_num(data, "frame_dt_s", source, "profile", positive=True),
        length_scale=scale,
        up_axis=_str(data, "up_axis", source, "profile", ("z", "y")),
        packing_fraction=phi,
        tau_h_m=_num(data, "tau_h_m", source, "profile", non_negative=True),
        roi=data["roi"],
        still_speed_mps=_num(s, "still_speed_mps", source, "segmentation", positive=True),
        dwell_s=_num(s, "dwell_s", source, "segmentation", positive=True),
        max_step_m=_num(s, "max_step_m", source, "segmentation", positive=True),
        cut_depth_m=_num(s, "cut_depth_m", source, "segmentation", non_negative=True),
        curl_rate_radps=math.radians(_num(s, "curl_rate_dps", source, "segmentation", positive=True)),
        min_curl_rad=math.radians(_num(s, "min_curl_deg", source, "segmentation", positive=True)),
        lift_speed_mps=_num(s, "lift_speed_mps", source, "segmentation", positive=True),
        resolution_m=_num(h, "resolution_m", source, "heightmap", positive=True),
        bounds_m=bounds,
        tool_margin_m=_num(h, "tool_margin_m", source, "heightmap", non_negative=True),
        empty_is_ground=h["empty_is_ground"],
        surface=_str(h, "surface", source, "heightmap", SURFACES),
        source=source,
        raw=data,
    )


def load_profile(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> ChronoProfile:
    """The defaults, then the YAML at ``path`` (if any), then ``overrides``; a bad key or value raises
    one :class:`~wam.errors.InputError` naming the file."""
    data = _read_yaml(default_profile_path())
    source = "<default profile>"
    if path is not None:
        source = str(path)
        data = _merge(data, _read_yaml(Path(path)), source)
    if overrides:
        source = f"{source} (+overrides)"
        data = _merge(data, overrides, source)
    return _parse(data, source)
