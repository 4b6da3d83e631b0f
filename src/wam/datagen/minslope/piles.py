"""Parametrised, seeded pile geometries on the MinSlope workspace, and the geometry-disjoint splits.

Every family builds the largest pile a footprint can carry at rest (height = tan(theta_d) times the
distance to the footprint's edge, the "maximal sandpile", theta_d a degree below the repose angle, as
poured piles stand; :data:`.relax.STOP_MARGIN_RAD`), optionally capped
(a truncated top) or combined (several peaks), scaled so that its volume hits the target, and then
relaxed with the eight-neighbour kernel so the discrete surface obeys the talus everywhere. The pile
stands on flat ground (z = 0) near the middle of Omega with its work face on the +x side: the loader
comes from +x, heading about pi.

Splits are geometry-disjoint: each family has a primary shape parameter ``u`` in [0, 1) (cap ratio,
aspect, curvature, peak spread, roughness mode), whose range is cut into nine bins; train, val and test
own bins k = 0, 1, 2 (mod 3), so no validation or test pile shares a parameter bin with a training pile.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

from wam.datagen.minslope.materials import MATERIALS, Material
from wam.datagen.minslope.relax import STOP_MARGIN_RAD, relax_all
from wam.errors import InputError
from wam.geometry.grid import HeightGrid, workspace_grid

__all__ = [
    "FAMILIES",
    "SPLIT_SIZES",
    "PileSpec",
    "build_pile",
    "geometries",
    "test_configurations",
    "training_configurations",
    "validation_configurations",
]

FAMILIES: tuple[str, ...] = ("cone", "truncated_cone", "ridge", "curved_ridge", "multi_peak", "irregular")
SPLIT_SIZES: dict[str, int] = {"train": 24, "val": 12, "test": 32}
_SPLIT_INDEX = {"train": 0, "val": 1, "test": 2}
_N_BINS = 9


@dataclass(frozen=True)
class PileSpec:
    """One pile geometry (material-independent; the repose angle comes from the material).

    Attributes:
        family: One of :data:`FAMILIES`.
        volume_m3: Target volume above ground [m^3] (2,000-4,000).
        center_xy_m: Pile centre in the world frame [m].
        u: Primary shape parameter in [0, 1) (its bin decides the split).
        orientation_rad: Long-axis angle from +y for ridges, rotation of peak layouts [rad].
        seed: Seed of the family's random parts (peak layout, footprint noise).
        split: "train", "val" or "test".
        index: Position in its split's list.
    """

    family: str
    volume_m3: float
    center_xy_m: tuple[float, float]
    u: float
    orientation_rad: float = 0.0
    seed: int = 0
    split: str = "train"
    index: int = 0
    extra: tuple[float, ...] = field(default=())

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise InputError(f"pile family {self.family!r} unknown; known: {', '.join(FAMILIES)}")
        if not 500.0 <= self.volume_m3 <= 6000.0:
            raise InputError(f"pile volume {self.volume_m3} m^3 outside 500-6000 m^3")

    @property
    def name(self) -> str:
        return f"{self.split}-{self.index:02d}-{self.family}"

    def build(self, material: Material) -> HeightGrid:
        """The relaxed pile on Omega for ``material`` (a fresh copy; built once and cached)."""
        return workspace_grid(build_pile(self, material.repose_angle_rad).copy())


def _coords():
    g = workspace_grid()
    xs, ys = g.cell_centers()
    return np.meshgrid(xs, ys, indexing="ij")


def _shape(spec: PileSpec, scale: float, tan_t: float) -> np.ndarray:
    """Unrelaxed heights of ``spec`` with every length multiplied by ``scale`` (heights scale too)."""
    X, Y = _coords()
    cx, cy = spec.center_xy_m
    dx, dy = X - cx, Y - cy
    rng = np.random.default_rng(spec.seed)
    ca, sa = math.cos(spec.orientation_rad), math.sin(spec.orientation_rad)
    # Pile frame: p along the long axis (the orientation from +y), q across it.
    p = -sa * dx + ca * dy
    q = ca * dx + sa * dy
    u = spec.u
    if spec.family in ("cone", "truncated_cone"):
        r = 10.0 * scale
        z = tan_t * np.maximum(r - np.hypot(dx, dy), 0.0)
        if spec.family == "truncated_cone":
            # Plateau at 45-80 % of the apex height.
            z = np.minimum(z, (0.45 + 0.35 * u) * tan_t * r)
        return z
    if spec.family == "ridge":
        # Windrow: half-width w, straight crest of length 2 a (a/w from 0.4 to 1.6), flat-topped if u high.
        w = 7.0 * scale
        a = w * (0.4 + 1.2 * u)
        d = np.hypot(np.maximum(np.abs(p) - a, 0.0), q)
        z = tan_t * np.maximum(w - d, 0.0)
        return np.minimum(z, tan_t * w * (1.0 - 0.25 * (spec.extra[0] if spec.extra else 0.0)))
    if spec.family == "curved_ridge":
        # Crest on a circular arc through the centre, bulging towards +x (convex face) for even seeds
        # and away (concave face) for odd ones; u sets the radius, extra[0] the arc length.
        w = 6.0 * scale
        radius = w * (1.5 + 3.0 * u)
        arc_len = w * (1.5 + 2.0 * (spec.extra[0] if spec.extra else 0.5))
        half_span = min(0.5 * arc_len / radius, 0.5 * math.pi)
        sign = 1.0 if spec.seed % 2 == 0 else -1.0
        qq = sign * q + radius  # across-axis coordinate from the arc centre
        phi = np.arctan2(p, qq)
        d_arc = np.abs(np.hypot(qq, p) - radius)
        side = np.where(phi >= 0.0, 1.0, -1.0)
        d_end = np.hypot(qq - radius * math.cos(half_span), p - side * radius * math.sin(half_span))
        d = np.where(np.abs(phi) <= half_span, d_arc, d_end)
        return tan_t * np.maximum(w - d, 0.0)
    if spec.family == "multi_peak":
        # 2-4 overlapping cones of different sizes; u spreads the peaks apart.
        n = 2 + int(rng.integers(0, 3))
        z = np.zeros_like(X)
        spread = (3.0 + 5.0 * u) * scale
        for k in range(n):
            ang = spec.orientation_rad + 2.0 * math.pi * k / n + rng.uniform(-0.4, 0.4)
            rr = spread * rng.uniform(0.5, 1.0)
            px, py = rr * math.cos(ang) * 0.7, rr * math.sin(ang)
            r = scale * 8.0 * rng.uniform(0.7, 1.0)
            z = np.maximum(z, tan_t * np.maximum(r - np.hypot(dx - px, dy - py), 0.0))
        return z
    if spec.family == "irregular":
        # A lumpy footprint (radius modulated by low Fourier modes, u picks the dominant mode's
        # strength), heaped to repose, with a partly dug-out, capped top.
        ang = np.arctan2(dy, dx)
        radius = np.full_like(ang, 10.0 * scale)
        for mode in range(2, 6):
            amp = (0.06 + 0.14 * u) if mode == 2 + (spec.seed % 3) else rng.uniform(0.0, 0.06)
            radius *= 1.0 + amp * np.cos(mode * ang + rng.uniform(0.0, 2.0 * math.pi))
        inside = np.hypot(dx, dy) < radius
        dist = ndimage.distance_transform_edt(inside) * workspace_grid().resolution_m
        z = tan_t * dist
        return np.minimum(z, float(z.max()) * rng.uniform(0.6, 0.9))
    raise AssertionError(spec.family)


def _fit_inside(z: np.ndarray, *, rim: int, name: str) -> np.ndarray:
    occupied_i = np.flatnonzero(z.any(axis=1))
    occupied_j = np.flatnonzero(z.any(axis=0))
    n_i, n_j = z.shape
    shifts = []
    for occ, n in ((occupied_i, n_i), (occupied_j, n_j)):
        lo, hi = int(occ[0]), int(occ[-1])
        if hi - lo + 1 > n - 2 * rim:
            raise InputError(
                f"pile {name} is {(hi - lo + 1) * 0.2:.1f} m wide and does not fit in the workspace"
            )
        shifts.append(max(0, rim - lo) - max(0, hi - (n - 1 - rim)))
    if shifts == [0, 0]:
        return z
    return np.ascontiguousarray(np.roll(z, shifts, axis=(0, 1)))


@functools.lru_cache(maxsize=512)
def build_pile(spec: PileSpec, repose_angle_rad: float) -> np.ndarray:
    """Relaxed heights (300 x 300, float64, read-only) of ``spec`` at ``repose_angle_rad``."""
    # A poured pile stands at its dynamic angle, a degree below the repose angle the relaxation
    # enforces: a fresh cut then triggers a local slide, not a regrade of the whole face.
    tan_t = math.tan(repose_angle_rad - STOP_MARGIN_RAD)
    cell = workspace_grid().cell_area_m2
    scale = 1.0
    # Volume of a family is homogeneous of degree 3 in the scale (lengths and heights scale
    # together); two fixed-point steps absorb the discretisation.
    for _ in range(3):
        v = float(_shape(spec, scale, tan_t).sum()) * cell
        scale *= (spec.volume_m3 / v) ** (1.0 / 3.0)
    z = np.ascontiguousarray(_shape(spec, scale, tan_t), dtype=np.float64)
    # Keep 2 m of bare ground around the pile so spills and pushes stay inside Omega: a pile that
    # pokes into that rim is shifted by whole cells (volume unchanged) towards the middle.
    z = _fit_inside(z, rim=10, name=spec.name)
    relax_all(z, resolution_m=workspace_grid().resolution_m, repose_angle_rad=repose_angle_rad)
    z.setflags(write=False)
    return z


def _u_in_split(rng: np.random.Generator, split: str) -> float:
    bins = [k for k in range(_N_BINS) if k % 3 == _SPLIT_INDEX[split]]
    k = bins[int(rng.integers(0, len(bins)))]
    return (k + rng.uniform(0.02, 0.98)) / _N_BINS


@functools.lru_cache(maxsize=8)
def _geometries(split: str) -> tuple[PileSpec, ...]:
    n = SPLIT_SIZES[split]
    out = []
    rng = np.random.default_rng([20240917, _SPLIT_INDEX[split]])
    for k in range(n):
        family = FAMILIES[k % len(FAMILIES)]
        volume = float(rng.uniform(2000.0, 4000.0))
        center = (float(rng.uniform(22.0, 27.0)), float(rng.uniform(27.0, 33.0)))
        orient = float(rng.uniform(-0.35, 0.35))
        if family == "multi_peak":
            orient = float(rng.uniform(0.0, 2.0 * math.pi))
        out.append(
            PileSpec(
                family=family,
                volume_m3=round(volume, 1),
                center_xy_m=(round(center[0], 2), round(center[1], 2)),
                u=round(_u_in_split(rng, split), 4),
                orientation_rad=round(orient, 4),
                seed=int(rng.integers(0, 2**31 - 1)),
                split=split,
                index=k,
                extra=(round(float(rng.uniform(0.0, 1.0)), 4),),
            )
        )
    return tuple(out)


def geometries(split: str) -> list[PileSpec]:
    """The deterministic pile geometries of ``split`` ("train": 24, "val": 12, "test": 32)."""
    if split not in SPLIT_SIZES:
        raise InputError(f"split {split!r} unknown; known: {', '.join(SPLIT_SIZES)}")
    return list(_geometries(split))


def _configurations(split: str, n: int, seed0: int) -> list[tuple[PileSpec, Material, int]]:
    geoms = geometries(split)
    mats = list(MATERIALS.values())
    # Materials rotate with a stride coprime to the family count, so each family meets every material.
    return [(geoms[i % len(geoms)], mats[(i + i // len(geoms)) % len(mats)], seed0 + i) for i in range(n)]


def test_configurations(n: int = 32) -> list[tuple[PileSpec, Material, int]]:
    """The planner's test episodes: (pile, material, seed), deterministic; n = 32 covers every test pile."""
    return _configurations("test", n, 70_000)


def validation_configurations(n: int = 12) -> list[tuple[PileSpec, Material, int]]:
    """Validation episodes (pile, material, seed), deterministic."""
    return _configurations("val", n, 50_000)


def training_configurations() -> list[tuple[PileSpec, Material]]:
    """All 24 training geometries x 4 materials (SAC resets sample from these)."""
    return [(g, m) for g in geometries("train") for m in MATERIALS.values()]


test_configurations.__test__ = False  # not a pytest test when imported into a test module
