"""Points and particles to height maps at 0.2 m.

Two conversions for particles (physics.md): the *top surface* (per-cell maximum of z + r, what a
LiDAR or a camera would see) and the *mass-based* height ``h = sum(V_solid) / (phi A_cell)``
(equivalently ``sum(m) / (rho_bulk A_cell)``), which conserves the bulk volume exactly. The two
differ: the top surface ignores voids under an overhang and the packing of the particles, the mass
height assumes material stands in columns on the ground (z = 0) at the bulk packing fraction.
A cell with fewer than ``min_points`` points is NaN (invalid, never zero) unless ``empty_is_ground``
says the domain has a known floor at z = 0.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from wam.errors import InputError
from wam.geometry.grid import GridSpec, HeightGrid

__all__ = [
    "point_counts",
    "rasterize_mass",
    "rasterize_points_max",
    "rasterize_points_mean",
    "rasterize_top_surface",
]


def _bin(points: np.ndarray, spec: GridSpec, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Flat cell index of every point inside the grid, and the mask of those points."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise InputError(f"{what}: points must have shape (P, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError(f"{what}: {int((~np.isfinite(pts).all(axis=1)).sum())} points are not finite")
    i = np.floor((pts[:, 0] - spec.x0_m) / spec.resolution_m).astype(np.int64)
    j = np.floor((pts[:, 1] - spec.y0_m) / spec.resolution_m).astype(np.int64)
    inside = (i >= 0) & (i < spec.nx) & (j >= 0) & (j < spec.ny)
    return (i * spec.ny + j)[inside], inside


def _per_point(values, n: int, name: str, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim == 0:
        v = np.full(n, float(v))
    if v.shape != (n,):
        raise InputError(f"{what}: {name} must be a scalar or have shape ({n},), got {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise InputError(f"{what}: {name} must be finite and >= 0")
    return v


def _finish(values: np.ndarray, counts: np.ndarray, spec: GridSpec, *, min_points: int,
            empty_is_ground: bool, empty_value: np.ndarray | float = 0.0) -> HeightGrid:
    z = values.reshape(spec.shape)
    counts = counts.reshape(spec.shape)
    if empty_is_ground:
        # Known floor: cells short of points keep what their points say, and empty cells are ground.
        z = np.where(counts > 0, z, empty_value)
    else:
        z = np.where(counts >= max(int(min_points), 1), z, np.nan)
    return spec.grid(z)


def point_counts(points: np.ndarray, grid_spec: GridSpec | HeightGrid) -> np.ndarray:
    """Number of points per cell, shape ``(nx, ny)`` int64."""
    spec = GridSpec.of(grid_spec)
    flat, _ = _bin(points, spec, "point_counts")
    return np.bincount(flat, minlength=spec.nx * spec.ny).reshape(spec.shape)


def rasterize_top_surface(points: np.ndarray, radii: np.ndarray | float, grid_spec: GridSpec | HeightGrid, *,
                          min_points: int = 1, empty_is_ground: bool = False) -> HeightGrid:
    """Top-surface heights: per-cell maximum of ``z + r`` over the particles covering the cell [m].

    A particle covers its own cell and every cell whose centre lies under its plan square
    ``[x - r, x + r] x [y - r, y + r]``. Particles coarser than the cells (an MPM lattice of 0.4 m on
    0.2 m cells) then tile the surface as the cubes they stand for; binning centres only would leave
    three cells in four of such a lattice reading the layer below, or the ground.

    Args:
        points: Particle centres ``(P, 3)`` in the grid's frame [m].
        radii: Particle radii [m] (half the side of an MPM particle's cube), scalar or ``(P,)``.
        grid_spec: Target grid geometry.
        min_points: Fewest covering particles for a valid cell; sparser cells are NaN.
        empty_is_ground: The domain has a floor at z = 0: empty cells are 0, sparse ones keep their value.
    """
    spec = GridSpec.of(grid_spec)
    flat, inside = _bin(points, spec, "rasterize_top_surface")
    pts = np.asarray(points, dtype=np.float64)
    r = _per_point(radii, len(pts), "radii", "rasterize_top_surface")
    top = np.full(spec.nx * spec.ny, -np.inf)
    np.maximum.at(top, flat, pts[inside, 2] + r[inside])
    counts = np.bincount(flat, minlength=top.size)
    res = spec.resolution_m
    # Only a particle wider than a cell can reach another cell's centre (at exactly a cell's width
    # only by a tie on the cell's edge): particles at or under the cell size skip the extra passes.
    big = inside & (r > 0.5 * res)
    if big.any():
        p, rb = pts[big], r[big]
        i0 = np.floor((p[:, 0] - spec.x0_m) / res).astype(np.int64)
        j0 = np.floor((p[:, 1] - spec.y0_m) / res).astype(np.int64)
        reach = int(np.ceil(rb.max() / res))
        for di in range(-reach, reach + 1):
            for dj in range(-reach, reach + 1):
                if di == 0 and dj == 0:
                    continue
                i, j = i0 + di, j0 + dj
                cx = spec.x0_m + (i + 0.5) * res
                cy = spec.y0_m + (j + 0.5) * res
                hit = ((i >= 0) & (i < spec.nx) & (j >= 0) & (j < spec.ny)
                       & (np.abs(cx - p[:, 0]) <= rb) & (np.abs(cy - p[:, 1]) <= rb))
                cells = i[hit] * spec.ny + j[hit]
                np.maximum.at(top, cells, p[hit, 2] + rb[hit])
                counts += np.bincount(cells, minlength=top.size)
    # A particle resting on the floor tops out above 0, so the floor itself is the empty value.
    return _finish(top, counts, spec, min_points=min_points, empty_is_ground=empty_is_ground)


def rasterize_mass(points: np.ndarray, grid_spec: GridSpec | HeightGrid, *,
                   particle_volume_m3: np.ndarray | float | None = None,
                   packing_fraction: float | None = None,
                   masses_kg: np.ndarray | None = None, bulk_density_kg_m3: float | None = None,
                   footprint_m: np.ndarray | float = 0.0, min_points: int = 1,
                   empty_is_ground: bool = False) -> HeightGrid:
    """Mass-based heights ``sum(V_solid) / (phi A_cell)`` or ``sum(m) / (rho_bulk A_cell)`` [m].

    Give either ``particle_volume_m3`` (solid volume per particle, scalar or ``(P,)``) with
    ``packing_fraction`` phi, or ``masses_kg`` with ``bulk_density_kg_m3``. Only the plan position of
    each particle matters: the material is taken to stand in columns on z = 0. With ``footprint_m``
    > 0 (scalar or ``(P,)``) each particle's volume is shared among the cells its plan square of that
    side overlaps, in proportion to the overlap (an MPM particle is a cube of the lattice spacing: its
    column volume then moves smoothly as it moves instead of jumping a whole cell); else it goes to
    the cell of its centre. A particle is on the grid when its centre is; a square overhanging the
    grid's edge is moved back inside it. The bulk volume of the particles on the grid is conserved exactly
    (``sum(h) A_cell``) in valid cells.
    """
    spec = GridSpec.of(grid_spec)
    what = "rasterize_mass"
    pts = np.asarray(points, dtype=np.float64)
    if (particle_volume_m3 is None) == (masses_kg is None):
        raise InputError(f"{what}: give either particle_volume_m3 and packing_fraction, or masses_kg and "
                         "bulk_density_kg_m3")
    if particle_volume_m3 is not None:
        if packing_fraction is None or not 0 < packing_fraction <= 1:
            raise InputError(f"{what}: packing_fraction must be in (0, 1], got {packing_fraction}")
        bulk = _per_point(particle_volume_m3, len(pts), "particle_volume_m3", what) / packing_fraction
    else:
        if bulk_density_kg_m3 is None or not bulk_density_kg_m3 > 0:
            raise InputError(f"{what}: bulk_density_kg_m3 must be positive, got {bulk_density_kg_m3}")
        bulk = _per_point(masses_kg, len(pts), "masses_kg", what) / bulk_density_kg_m3
    flat, inside = _bin(pts, spec, what)
    side = _per_point(footprint_m, len(pts), "footprint_m", what)
    if np.any(side > 0):
        volume, counts = _spread_squares(pts[inside], bulk[inside], spec, side[inside])
    else:
        volume = np.bincount(flat, weights=bulk[inside], minlength=spec.nx * spec.ny)
        counts = np.bincount(flat, minlength=spec.nx * spec.ny)
    area = spec.resolution_m * spec.resolution_m
    return _finish(volume / area, counts, spec, min_points=min_points, empty_is_ground=empty_is_ground)


def _spread_squares(pts: np.ndarray, bulk: np.ndarray, spec: GridSpec,
                    side_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell sums of ``bulk`` shared by the overlap of each point's plan square (side ``side_m``)
    with the cells, and the number of squares touching each cell (flat arrays). The points lie on the
    grid; a square reaching over its edge is moved back inside (squares wider than the grid are cut)."""
    res = spec.resolution_m
    half = 0.5 * side_m
    # A point without a footprint is a square too narrow to leave its cell.
    width = np.maximum(side_m, 1e-9 * res) / res
    # Lower square edges in cell units, kept so that the square lies inside the grid.
    lo_x = np.clip((pts[:, 0] - half - spec.x0_m) / res, 0.0, np.maximum(spec.nx - width, 0.0))
    lo_y = np.clip((pts[:, 1] - half - spec.y0_m) / res, 0.0, np.maximum(spec.ny - width, 0.0))
    i0, j0 = np.floor(lo_x).astype(np.int64), np.floor(lo_y).astype(np.int64)
    span = int(np.ceil(float(side_m.max(initial=0.0)) / res)) + 1
    volume = np.zeros(spec.nx * spec.ny)
    counts = np.zeros(spec.nx * spec.ny, np.int64)
    for di in range(span):
        i = i0 + di
        wx = np.clip(np.minimum(lo_x + width, i + 1) - np.maximum(lo_x, i), 0.0, None) / width
        for dj in range(span):
            j = j0 + dj
            wy = np.clip(np.minimum(lo_y + width, j + 1) - np.maximum(lo_y, j), 0.0, None) / width
            w = wx * wy
            hit = (w > 0) & (i >= 0) & (i < spec.nx) & (j >= 0) & (j < spec.ny)
            cells = i[hit] * spec.ny + j[hit]
            volume += np.bincount(cells, weights=bulk[hit] * w[hit], minlength=volume.size)
            counts += np.bincount(cells, minlength=volume.size)
    return volume, counts


def rasterize_points_max(points: np.ndarray, grid_spec: GridSpec | HeightGrid, *, min_points: int = 1,
                         empty_is_ground: bool = False) -> HeightGrid:
    """Per-cell maximum z of a point cloud (LiDAR) [m]; cells with fewer than ``min_points`` are NaN."""
    return rasterize_top_surface(points, 0.0, grid_spec, min_points=min_points,
                                 empty_is_ground=empty_is_ground)


@nb.njit(cache=True, nogil=True)
def _cell_sums(points, x0, y0, res, nx, ny):  # pragma: no cover - numba
    """Per-cell sums of z and point counts (flat, in point order: np.bincount's floats) of the points
    on the grid, and the number of points that are not finite (those are left out)."""
    total = np.zeros(nx * ny)
    counts = np.zeros(nx * ny, np.int64)
    bad = 0
    for p in range(points.shape[0]):
        x, y, z = points[p, 0], points[p, 1], points[p, 2]
        if not (np.isfinite(x) and np.isfinite(y) and np.isfinite(z)):
            bad += 1
            continue
        i = np.int64(np.floor((x - x0) / res))
        j = np.int64(np.floor((y - y0) / res))
        if (i >= 0) & (i < nx) & (j >= 0) & (j < ny):  # bitwise: numba's and-chains are slow
            c = i * ny + j
            total[c] += z
            counts[c] += 1
    return total, counts, bad


def rasterize_points_mean(points: np.ndarray, grid_spec: GridSpec | HeightGrid, *, min_points: int = 1,
                          empty_is_ground: bool = False) -> HeightGrid:
    """Per-cell mean z of a point cloud (LiDAR) [m]; cells with fewer than ``min_points`` are NaN."""
    spec = GridSpec.of(grid_spec)
    what = "rasterize_points_mean"
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"{what}: points must have shape (P, 3), got {pts.shape}")
    # One pass over the points (a LiDAR map holds ~10^5 to 10^6 per grid): binning, sums, counts.
    total, counts, bad = _cell_sums(np.ascontiguousarray(pts), float(spec.x0_m), float(spec.y0_m),
                                    float(spec.resolution_m), int(spec.nx), int(spec.ny))
    if bad:
        raise InputError(f"{what}: {bad} points are not finite")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / counts
    return _finish(mean, counts, spec, min_points=min_points, empty_is_ground=empty_is_ground)
