"""Simulated LiDARs: a beam pattern ray-cast against a height field and box occluders, with noise.

The terrain surface is the bilinear interpolation of a :class:`HeightGrid`'s cell-centre heights (its
border values extend outward), so rays meet a continuous surface and the cell-centre heights are the
ground truth a converter should recover. Rays march with a safe step bounded by the surface's
Lipschitz constant (a height field cannot rise faster than its steepest cell-to-cell slope), then
bisect the crossing. Oriented boxes (the loader's bucket) occlude and return points like any
surface, as a real sensor sees its own machine. Occlusion by the pile itself falls out of the ray
cast. Range noise is Gaussian along the beam; dropouts remove random returns; beams with no return
(sky, beyond range, dropped) are NaN in the organized cloud, as drivers publish them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba as nb
import numpy as np

from wam.geometry.grid import HeightGrid

__all__ = ["LidarSpec", "cast_rays", "default_lidars", "surface_height"]


@nb.njit(cache=True, inline="always")
def _height(z, x0, y0, res, x, y):
    nx, ny = z.shape
    fi = (x - x0) / res - 0.5
    fj = (y - y0) / res - 0.5
    fi = min(max(fi, 0.0), nx - 1.0)
    fj = min(max(fj, 0.0), ny - 1.0)
    i0 = min(int(fi), nx - 2) if nx > 1 else 0
    j0 = min(int(fj), ny - 2) if ny > 1 else 0
    ax = fi - i0
    ay = fj - j0
    i1 = min(i0 + 1, nx - 1)
    j1 = min(j0 + 1, ny - 1)
    return (
        (1 - ax) * (1 - ay) * z[i0, j0]
        + ax * (1 - ay) * z[i1, j0]
        + (1 - ax) * ay * z[i0, j1]
        + ax * ay * z[i1, j1]
    )


@nb.njit(cache=True)
def _surface_many(z, x0, y0, res, xs, ys, out):
    for k in range(xs.shape[0]):
        out[k] = _height(z, x0, y0, res, xs[k], ys[k])


def surface_height(grid: HeightGrid, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Height of the simulated (bilinear) terrain surface at world points [m]."""
    x = np.ascontiguousarray(x_m, dtype=np.float64).reshape(-1)
    y = np.ascontiguousarray(y_m, dtype=np.float64).reshape(-1)
    out = np.empty_like(x)
    _surface_many(
        np.ascontiguousarray(grid.z, dtype=np.float64),
        float(grid.x0_m),
        float(grid.y0_m),
        float(grid.resolution_m),
        x,
        y,
        out,
    )
    return out.reshape(np.shape(x_m))


@nb.njit(cache=True)
def _box_hit(o, d, centre, rot, half):
    # Slab test in the box frame: rot's columns are the box axes in the world.
    tmin, tmax = -1e30, 1e30
    for a in range(3):
        oa = (o[0] - centre[0]) * rot[0, a] + (o[1] - centre[1]) * rot[1, a] + (o[2] - centre[2]) * rot[2, a]
        da = d[0] * rot[0, a] + d[1] * rot[1, a] + d[2] * rot[2, a]
        if abs(da) < 1e-12:
            if abs(oa) > half[a]:
                return np.inf
            continue
        t1 = (-half[a] - oa) / da
        t2 = (half[a] - oa) / da
        if t1 > t2:
            t1, t2 = t2, t1
        tmin = max(tmin, t1)
        tmax = min(tmax, t2)
        if tmin > tmax:
            return np.inf
    if tmax < 0:
        return np.inf
    return max(tmin, 0.0)


@nb.njit(cache=True, parallel=True)
def _cast(
    z, x0, y0, res, bmax, blip, bsize, zmax, origin, dirs, min_range, max_range, centres, rots, halves, out
):
    nbx, nby = bmax.shape
    reach = bsize * res  # a point at least this far inside its block's neighbourhood, horizontally
    for k in nb.prange(dirs.shape[0]):
        d = dirs[k]
        dh = np.sqrt(d[0] * d[0] + d[1] * d[1])
        best = np.inf
        for b in range(centres.shape[0]):
            tb = _box_hit(origin, d, centres[b], rots[b], halves[b])
            if tb < best:
                best = tb
        t = min_range
        t_end = min(max_range, best)
        hit = np.inf
        step = 0.02
        cap = reach / dh if dh > 1e-9 else 1e30
        while t < t_end:
            px = origin[0] + t * d[0]
            py = origin[1] + t * d[1]
            pz = origin[2] + t * d[2]
            if d[2] >= 0.0 and pz > zmax:
                break
            gap = pz - _height(z, x0, y0, res, px, py)
            if gap <= 0.0:
                lo, hi = max(t - step, min_range), t
                for _ in range(30):
                    mid = 0.5 * (lo + hi)
                    g = (
                        origin[2]
                        + mid * d[2]
                        - _height(z, x0, y0, res, origin[0] + mid * d[0], origin[1] + mid * d[1])
                    )
                    if g > 0.0:
                        lo = mid
                    else:
                        hi = mid
                hit = 0.5 * (lo + hi)
                break
            # Two safe steps within the block's neighbourhood (both capped so the ray stays in it):
            # the gap shrinks at most at rate lip * |d_h| - d_z, and the ray cannot meet the
            # surface while it is above the neighbourhood's highest point.
            bi = min(max(int((px - x0) / reach), 0), nbx - 1)
            bj = min(max(int((py - y0) / reach), 0), nby - 1)
            rate = blip[bi, bj] * dh - d[2]
            s1 = gap / rate if rate > 1e-9 else 1e30
            above = pz - bmax[bi, bj]
            s2 = 0.0
            if above > 0.0:
                s2 = above / (-d[2]) if d[2] < -1e-9 else 1e30
            step = min(max(s1, s2, 0.02), cap)
            t += step
        out[k] = min(hit, best) if min(hit, best) <= max_range else np.inf


def _block_bounds(z: np.ndarray, res: float, bsize: int) -> tuple[np.ndarray, np.ndarray]:
    """Per block of ``bsize`` cells: max height and max slope over the block and its 8 neighbours."""
    nx, ny = z.shape
    nbx, nby = -(-nx // bsize), -(-ny // bsize)
    pad = np.pad(z, ((0, nbx * bsize - nx), (0, nby * bsize - ny)), mode="edge")
    gx = np.abs(np.diff(pad, axis=0, append=pad[-1:])) / res
    gy = np.abs(np.diff(pad, axis=1, append=pad[:, -1:])) / res
    slope = np.hypot(gx, np.maximum(gy, np.roll(gy, 1, axis=0)))
    slope = np.maximum(slope, np.hypot(np.roll(gx, 1, axis=1), gy))

    def blocks(a, op):
        return op(op(a.reshape(nbx, bsize, nby, bsize), axis=3), axis=1)

    hmax, lip = blocks(pad, np.max), blocks(slope, np.max)

    def dilate(a):
        p = np.pad(a, 1, mode="edge")
        return np.max([p[i : i + nbx, j : j + nby] for i in range(3) for j in range(3)], axis=0)

    # A bilinear surface's gradient is bounded by its cells' differences; 1.05 covers the diagonal mix.
    return dilate(hmax), 1.05 * dilate(lip) + 1e-6


def cast_rays(
    grid: HeightGrid,
    origin: np.ndarray,
    directions: np.ndarray,
    *,
    max_range_m: float,
    min_range_m: float = 0.5,
    boxes: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = (),
    block_cells: int = 8,
) -> np.ndarray:
    """Ranges [m] along unit ``directions (R, 3)`` from ``origin (3,)`` to the terrain or a box; inf: none.

    Args:
        boxes: Oriented boxes ``(centre (3,), rotation (3, 3) box-to-world, half_sizes (3,))``.
        block_cells: Side of the blocks whose height and slope bounds set the marching step.
    """
    z = np.ascontiguousarray(grid.z, dtype=np.float64)
    res = float(grid.resolution_m)
    bmax, blip = _block_bounds(z, res, block_cells)
    centres = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, 3)
    rots = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, 3, 3)
    halves = np.array([b[2] for b in boxes], dtype=np.float64).reshape(-1, 3)
    out = np.empty(directions.shape[0], dtype=np.float64)
    _cast(
        z,
        float(grid.x0_m),
        float(grid.y0_m),
        res,
        bmax,
        blip,
        block_cells,
        float(z.max()),
        np.asarray(origin, np.float64),
        np.ascontiguousarray(directions, dtype=np.float64),
        float(min_range_m),
        float(max_range_m),
        centres,
        rots,
        halves,
        out,
    )
    return out


def gradient_beams(
    n: int = 40, *, low_deg: float = -28.0, horizon_deg: float = -2.0, up: int = 4, up_deg: float = 6.0
) -> tuple[float, ...]:
    """A "gradient" beam pattern: beams packed toward the horizon, where ground hits spread farthest.

    ``n - up`` beams from ``low_deg`` to ``horizon_deg`` with spacing shrinking toward the horizon,
    plus ``up`` beams up to ``up_deg``, as long-range mining and automotive LiDARs do.
    """
    u = np.linspace(0.0, 1.0, n - up)
    down = horizon_deg + (low_deg - horizon_deg) * u**1.6
    above = np.linspace(horizon_deg, up_deg, up + 1)[1:]
    return tuple(float(v) for v in np.sort(np.concatenate([down, above])))


@dataclass(frozen=True)
class LidarSpec:
    """One LiDAR: mounting in base_link, beam pattern and error model.

    Attributes:
        name: Frame id of its points (``lidar_front``).
        topic: PointCloud2 topic.
        xyz_m: Mounting position in base_link [m].
        rpy_rad: Mounting roll, pitch, yaw in base_link [rad] (ROS convention, pitch > 0 looks down).
        vertical_deg: Elevation of each beam (ring) in the sensor frame [deg].
        azimuth_fov_deg: Horizontal field of view, centred on the sensor's x axis [deg].
        azimuth_step_deg: Horizontal resolution [deg].
        max_range_m: Farthest return [m].
        range_noise_m: Standard deviation of the range error [m].
        dropout: Probability that a return is lost.
    """

    name: str
    topic: str
    xyz_m: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]
    vertical_deg: tuple[float, ...] = field(default_factory=lambda: gradient_beams())
    azimuth_fov_deg: float = 120.0
    azimuth_step_deg: float = 0.5
    max_range_m: float = 60.0
    range_noise_m: float = 0.02
    dropout: float = 0.03

    @property
    def rings(self) -> int:
        return len(self.vertical_deg)

    @property
    def columns(self) -> int:
        return round(self.azimuth_fov_deg / self.azimuth_step_deg)

    def beam_directions(self) -> np.ndarray:
        """Unit beam directions in the sensor frame, ``(rings * columns, 3)``, ring-major (organized)."""
        el = np.deg2rad(np.asarray(self.vertical_deg))[:, None]
        az = np.deg2rad((np.arange(self.columns) + 0.5) * self.azimuth_step_deg - 0.5 * self.azimuth_fov_deg)
        az = az[None, :]
        d = np.stack(
            np.broadcast_arrays(np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)), axis=-1
        )
        return d.reshape(-1, 3)


def default_lidars() -> tuple[LidarSpec, ...]:
    """Front, left and right LiDARs on the cabin roof of a 5 t class loader (base_link = rear axle)."""
    tilt = np.deg2rad(8.0)
    return (
        LidarSpec("lidar_front", "/lidar/front/points", (1.30, 0.0, 2.55), (0.0, tilt, 0.0)),
        LidarSpec(
            "lidar_left",
            "/lidar/left/points",
            (1.00, 0.85, 2.45),
            (0.0, tilt, np.deg2rad(55.0)),
            azimuth_fov_deg=150.0,
        ),
        LidarSpec(
            "lidar_right",
            "/lidar/right/points",
            (1.00, -0.85, 2.45),
            (0.0, tilt, np.deg2rad(-55.0)),
            azimuth_fov_deg=150.0,
        ),
    )
