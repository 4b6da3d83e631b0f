"""Log profiles: which topic of a loader's bag is which, its frames, and the converter's thresholds.

A profile is a YAML file (see ``default_profile.yaml`` beside this module, which documents every key).
A user profile overrides any subset of the defaults; an unknown key is an error, so a typo never
silently falls back to a default. Nothing about a particular log is hard-coded elsewhere.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from wam.errors import InputError

__all__ = [
    "RANGES",
    "TIME_UNITS",
    "HeightmapOptions",
    "LidarTopic",
    "LogProfile",
    "SegmentationOptions",
    "default_profile_path",
    "load_profile",
]


def default_profile_path() -> Path:
    """Path of the default profile shipped with wam."""
    return Path(str(resources.files("wam.adapters.field").joinpath("default_profile.yaml")))


# Units a per-point time field may be written in, as seconds per unit.
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}


@dataclass(frozen=True)
class LidarTopic:
    """One LiDAR: its PointCloud2 topic and the frame its points are in.

    Attributes:
        time_field: The cloud's per-point time field (a spinning LiDAR's sweep: Ouster ``t``,
            Velodyne ``time``), relative to the header stamp; None: the cloud is taken at its stamp.
        time_scale_s: Seconds per unit of ``time_field`` (from the profile's ``time_unit``).
    """

    topic: str
    frame: str
    time_field: str | None = None
    time_scale_s: float = 1.0


@dataclass(frozen=True)
class SegmentationOptions:
    """Thresholds of the loading-event segmentation (SI: rad, m/s, s)."""

    boom_low_rad: float
    move_speed_mps: float
    speed_window_s: float
    dwell_s: float
    min_curl_rad: float
    min_lift_rad: float
    min_retreat_m: float
    min_approach_m: float
    curl_rate_radps: float
    lift_rate_radps: float
    max_pose_gap_s: float
    label_window_s: float


@dataclass(frozen=True)
class HeightmapOptions:
    """Height-map aggregation and post-scoop alignment options (SI)."""

    resolution_m: float
    pre_window_s: float
    min_points: int
    extent_m: float
    max_range_m: float
    self_filter_margin_m: float
    icp_max_distance_m: float
    icp_exclude_m: float
    calibration_tolerance_m: float


@dataclass(frozen=True)
class LogProfile:
    """A parsed log profile. ``source`` names the file it came from (for error messages)."""

    base_frame: str
    lidars: tuple[LidarTopic, ...]
    pose_topic: str
    joints_topic: str
    boom_joint: str
    bucket_joint: str
    volume_topic: str | None
    tf_static_topic: str
    labels_csv: str | None
    calibration: str | None
    kinematics: dict[str, float]
    bucket: dict[str, float]
    pose_frames: dict[str, tuple[float, float, float]]
    tau_h_m: float
    segmentation: SegmentationOptions
    heightmap: HeightmapOptions
    roi: str
    source: str = "<default profile>"
    raw: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)

    def make_bucket(self):
        """The profile's :class:`wam.geometry.bucket.Bucket` (defaults with its overrides)."""
        from wam.geometry.bucket import Bucket

        try:
            return Bucket(**self.bucket)
        except (TypeError, ValueError) as err:
            raise InputError(f"log profile {self.source}: bucket: {err}") from None

    def resolve(self, path: str | None, bag: Path) -> Path | None:
        """A sidecar path of the profile, relative paths taken next to ``bag``."""
        if path is None:
            return None
        p = Path(path)
        return p if p.is_absolute() else bag.parent / p


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text()
    except OSError as err:
        raise InputError(f"log profile {path}: cannot read it ({err.strerror})") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise InputError(f"log profile {path}: not valid YAML ({err})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise InputError(
            f"log profile {path}: expected a mapping at the top level, got {type(data).__name__}"
        )
    return data


def _merge(base: dict[str, Any], over: dict[str, Any], source: str, prefix: str = "") -> dict[str, Any]:
    """Deep-merge ``over`` into ``base``; a key that ``base`` lacks is a typo, reported with its path."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        name = f"{prefix}{key}"
        if key not in base:
            known = ", ".join(sorted(base))
            raise InputError(f"log profile {source}: unknown key {name!r} (known here: {known})")
        # kinematics is an open mapping of dimension overrides, checked by the kinematic model.
        if isinstance(base[key], dict) and base[key] and isinstance(value, dict):
            out[key] = _merge(base[key], value, source, f"{name}.")
        else:
            out[key] = copy.deepcopy(value)
    return out


# Plausible range and unit of every threshold of a profile: a value outside is almost always in
# another unit (cm for m, ms for s, rad for deg), which would otherwise give a store that validates
# but is wrong. Listed in docs/field-logs.md.
RANGES: dict[str, tuple[float, float, str]] = {
    "tau_h_m": (0.005, 0.5, "m"),
    "segmentation.boom_low_deg": (-65.0, -1.0, "deg"),
    "segmentation.move_speed_mps": (0.01, 2.0, "m/s"),
    "segmentation.speed_window_s": (0.05, 5.0, "s"),
    "segmentation.dwell_s": (0.1, 30.0, "s"),
    "segmentation.min_curl_deg": (2.0, 120.0, "deg"),
    "segmentation.min_lift_deg": (1.0, 90.0, "deg"),
    "segmentation.min_retreat_m": (0.2, 30.0, "m"),
    "segmentation.min_approach_m": (0.05, 30.0, "m"),
    "segmentation.curl_rate_dps": (0.5, 180.0, "deg/s"),
    "segmentation.lift_rate_dps": (0.5, 180.0, "deg/s"),
    "segmentation.max_pose_gap_s": (0.01, 10.0, "s"),
    "segmentation.label_window_s": (0.5, 600.0, "s"),
    "heightmap.resolution_m": (0.01, 2.0, "m"),
    "heightmap.pre_window_s": (0.1, 60.0, "s"),
    "heightmap.min_points": (1, 10_000, "points"),
    "heightmap.extent_m": (2.0, 200.0, "m"),
    "heightmap.max_range_m": (1.0, 300.0, "m"),
    "heightmap.self_filter_margin_m": (0.0, 2.0, "m"),
    "heightmap.icp_max_distance_m": (0.01, 5.0, "m"),
    "heightmap.icp_exclude_m": (0.0, 10.0, "m"),
    "heightmap.calibration_tolerance_m": (0.01, 2.0, "m"),
}


def _number(d: dict[str, Any], key: str, source: str, section: str, *, positive: bool = False) -> float:
    value = d.get(key)
    name = key if section == "profile" else f"{section}.{key}"
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InputError(f"log profile {source}: {name} must be a finite number, got {value!r}")
    if positive and value <= 0:
        raise InputError(f"log profile {source}: {name} must be positive, got {value!r}")
    if name in RANGES:
        lo, hi, unit = RANGES[name]
        if not lo <= value <= hi:
            raise InputError(
                f"log profile {source}: {name}: {value!r} {unit} is outside the plausible range "
                f"{lo:g}..{hi:g} {unit} (written in another unit?)"
            )
    return float(value)


def _parse(data: dict[str, Any], source: str) -> LogProfile:
    topics = data["topics"]
    lidars_raw = topics.get("lidars")
    if not isinstance(lidars_raw, list) or not lidars_raw:
        raise InputError(f"log profile {source}: topics.lidars must be a non-empty list of {{topic, frame}}")
    lidars = []
    for k, item in enumerate(lidars_raw):
        if (
            not isinstance(item, dict)
            or not isinstance(item.get("topic"), str)
            or not isinstance(item.get("frame"), str)
        ):
            raise InputError(f"log profile {source}: topics.lidars[{k}] must have string 'topic' and 'frame'")
        unknown = sorted(set(item) - {"topic", "frame", "time_field", "time_unit"})
        if unknown:
            raise InputError(f"log profile {source}: topics.lidars[{k}]: unknown key {unknown[0]!r} "
                             f"(known: topic, frame, time_field, time_unit)")
        time_field = item.get("time_field")
        if time_field is not None and not isinstance(time_field, str):
            raise InputError(f"log profile {source}: topics.lidars[{k}].time_field must be a field name")
        unit = item.get("time_unit", "s")
        if unit not in TIME_UNITS:
            raise InputError(f"log profile {source}: topics.lidars[{k}].time_unit must be one of "
                             f"{', '.join(TIME_UNITS)}, got {unit!r}")
        lidars.append(LidarTopic(item["topic"], item["frame"], time_field, TIME_UNITS[unit]))
    for key in ("pose", "joints", "boom_joint", "bucket_joint", "tf_static"):
        if not isinstance(topics.get(key), str):
            raise InputError(f"log profile {source}: topics.{key} must be a string, got {topics.get(key)!r}")
    if topics.get("volume") is not None and not isinstance(topics["volume"], str):
        raise InputError(f"log profile {source}: topics.volume must be a string or null")
    kin = data.get("kinematics") or {}
    if not isinstance(kin, dict):
        raise InputError(f"log profile {source}: kinematics must be a mapping of dimension overrides")
    for key in kin:
        _number(kin, key, source, "kinematics")
    bucket = data.get("bucket") or {}
    if not isinstance(bucket, dict):
        raise InputError(f"log profile {source}: bucket must be a mapping of Bucket fields")
    for key in bucket:
        _number(bucket, key, source, "bucket", positive=True)
    pose_frames_raw = data.get("pose_frames") or {}
    if not isinstance(pose_frames_raw, dict):
        raise InputError(f"log profile {source}: pose_frames must map frame names to lever arms [x, y, z] m")
    pose_frames = {}
    for name, arm in pose_frames_raw.items():
        if not (isinstance(arm, list) and len(arm) == 3 and all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and abs(v) <= 20
                for v in arm)):
            raise InputError(f"log profile {source}: pose_frames.{name} must be a lever arm [x, y, z] in m "
                             f"(each within 20 m of base_frame), got {arm!r}")
        pose_frames[str(name)] = (float(arm[0]), float(arm[1]), float(arm[2]))
    tau_h = _number(data, "tau_h_m", source, "profile")
    s = data["segmentation"]
    seg = SegmentationOptions(
        boom_low_rad=math.radians(_number(s, "boom_low_deg", source, "segmentation")),
        move_speed_mps=_number(s, "move_speed_mps", source, "segmentation", positive=True),
        speed_window_s=_number(s, "speed_window_s", source, "segmentation", positive=True),
        dwell_s=_number(s, "dwell_s", source, "segmentation", positive=True),
        min_curl_rad=math.radians(_number(s, "min_curl_deg", source, "segmentation", positive=True)),
        min_lift_rad=math.radians(_number(s, "min_lift_deg", source, "segmentation", positive=True)),
        min_retreat_m=_number(s, "min_retreat_m", source, "segmentation", positive=True),
        min_approach_m=_number(s, "min_approach_m", source, "segmentation", positive=True),
        curl_rate_radps=math.radians(_number(s, "curl_rate_dps", source, "segmentation", positive=True)),
        lift_rate_radps=math.radians(_number(s, "lift_rate_dps", source, "segmentation", positive=True)),
        max_pose_gap_s=_number(s, "max_pose_gap_s", source, "segmentation", positive=True),
        label_window_s=_number(s, "label_window_s", source, "segmentation", positive=True),
    )
    h = data["heightmap"]
    min_points = h.get("min_points")
    if isinstance(min_points, bool) or not isinstance(min_points, int) or min_points < 1:
        raise InputError(f"log profile {source}: heightmap.min_points must be an integer >= 1")
    _number(h, "min_points", source, "heightmap")
    hm = HeightmapOptions(
        resolution_m=_number(h, "resolution_m", source, "heightmap", positive=True),
        pre_window_s=_number(h, "pre_window_s", source, "heightmap", positive=True),
        min_points=min_points,
        extent_m=_number(h, "extent_m", source, "heightmap", positive=True),
        max_range_m=_number(h, "max_range_m", source, "heightmap", positive=True),
        self_filter_margin_m=_number(h, "self_filter_margin_m", source, "heightmap"),
        icp_max_distance_m=_number(h, "icp_max_distance_m", source, "heightmap", positive=True),
        icp_exclude_m=_number(h, "icp_exclude_m", source, "heightmap"),
        calibration_tolerance_m=_number(h, "calibration_tolerance_m", source, "heightmap", positive=True),
    )
    for key in ("labels_csv", "calibration"):
        if data.get(key) is not None and not isinstance(data[key], str):
            raise InputError(f"log profile {source}: {key} must be a path string or null")
    if not isinstance(data.get("roi"), str):
        raise InputError(f"log profile {source}: roi must be the name of an ROI spec")
    return LogProfile(
        base_frame=str(data["base_frame"]),
        lidars=tuple(lidars),
        pose_topic=topics["pose"],
        joints_topic=topics["joints"],
        boom_joint=topics["boom_joint"],
        bucket_joint=topics["bucket_joint"],
        volume_topic=topics.get("volume"),
        tf_static_topic=topics["tf_static"],
        labels_csv=data.get("labels_csv"),
        calibration=data.get("calibration"),
        kinematics={k: float(v) for k, v in kin.items()},
        bucket={k: float(v) for k, v in bucket.items()},
        pose_frames=pose_frames,
        tau_h_m=tau_h,
        segmentation=seg,
        heightmap=hm,
        roi=data["roi"],
        source=source,
        raw=data,
    )


def load_profile(path: str | Path | None = None, *, overrides: dict[str, Any] | None = None) -> LogProfile:
    """Load a log profile: the defaults, then the YAML at ``path`` (if any), then ``overrides``.

    Raises:
        InputError: The file cannot be read, is not YAML, has an unknown key or a bad value.
    """
    base = _read_yaml(default_profile_path())
    source = "<default profile>"
    data = base
    if path is not None:
        source = str(path)
        data = _merge(base, _read_yaml(Path(path)), source)
    if overrides:
        source = f"{source} (+overrides)"
        data = _merge(data, overrides, source)
    return _parse(data, source)
