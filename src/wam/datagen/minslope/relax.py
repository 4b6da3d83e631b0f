"""Mass-conserving avalanche relaxation of a height field to the angle of repose.

Thermal erosion (Musgrave, Kolb & Mace 1989) with eight neighbours and a distance-scaled talus:
wherever the drop from a cell to a neighbour exceeds ``dist * tan(theta)`` (``dist`` = dx on the
axes, sqrt(2) dx on the diagonals), the cell sheds half of its largest excess, shared among its
downhill neighbours in proportion to their excess. Material only moves between cells of equal area,
and the shed amount is the exact sum of what the neighbours receive, so the total volume is invariant
to rounding. Because the diagonals have their own talus, the diagonal slope settles at theta, not
at arctan(sqrt(2) tan theta) as with four neighbours.

Avalanches start above the (static) angle of repose theta and stop at a slightly lower dynamic
angle ``theta_d = theta - stop_margin`` (about one degree for dry granular media): a cell sheds when
a drop exceeds the static talus, and each shed brings its steepest downhill neighbour exactly to the
dynamic talus (with proportional sharing every other receiver ends at or below it).

A cut into a face at repose makes the face above retreat parallel to itself up to the crest (as real
stockpile faces do when undercut). With cell-to-neighbour moves that transport costs O(L^2) moves per
column of L cells, so :func:`relax_multilevel` first relaxes block-averaged heights on 6x and 3x
coarser grids (talus scaled with the spacing), adds each level's block-constant change back to the
fine heights (exact in volume), and finishes on the fine grid, where only local fixes remain.

The kernel is a worklist (queue of cells to check), seeded with the cells a scoop touched: only the
avalanche front is visited, never the whole grid. A cell re-enters the queue when it or a neighbour
changed, so when the queue drains every cell has been checked since its last change, which is the
stopping criterion: no slope in any of the eight directions exceeds the talus by more than ``tol_m``.
Cells outside the grid are a wall (no flux), so the volume inside the grid is conserved.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "STOP_MARGIN_RAD",
    "BlockLevels",
    "max_slope_excess_deg",
    "relax",
    "relax_all",
    "relax_multilevel",
    "talus_heights",
]

# Avalanches stop this far below the static repose angle (dynamic angle of repose).
STOP_MARGIN_RAD = math.radians(1.0)

# Neighbour offsets: 4 axis neighbours then 4 diagonals.
_DI = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DJ = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


def talus_heights(resolution_m: float, repose_angle_rad: float) -> tuple[float, float]:
    """Largest stable height drop to an axis and to a diagonal neighbour [m]."""
    t = math.tan(repose_angle_rad)
    return resolution_m * t, math.sqrt(2.0) * resolution_m * t


@nb.njit(cache=True)
def _relax_kernel(
    z, seeds, talus_axis, talus_diag, stop_axis, stop_diag, tol, max_visits, di, dj, changed
):  # pragma: no cover - numba
    # The queue holds (i, j) pairs and wraps with a compare, not a modulo: integer division was a
    # large share of the cost of a visit.
    #
    # Invariant: a cell not in the queue is stable towards all eight neighbours. A shed keeps it
    # true with few re-checks: the shedding cell itself ends stable (its steepest receiver sits at
    # the stopping talus, every other drop is smaller, and stop < talus), a receiver got higher and
    # must be re-checked, and a non-receiving neighbour can only have become unstable towards the
    # shedding cell (its other neighbours did not sink), which is tested on the spot. Re-queueing
    # all nine cells after every shed, as before, cost about three times the visits.
    #
    # ``changed`` (i_min, i_max, j_min, j_max) is widened to every cell whose height changed.
    nx, ny = z.shape
    n = nx * ny
    inq = np.zeros(n, dtype=np.bool_)
    qi = np.empty(n, dtype=np.int32)  # ring buffer: each cell is in it at most once
    qj = np.empty(n, dtype=np.int32)
    head = 0
    tail = 0
    count = 0
    for k in range(seeds.shape[0]):
        c = seeds[k]
        if c >= 0 and c < n and not inq[c]:
            inq[c] = True
            qi[tail] = c // ny
            qj[tail] = c - (c // ny) * ny
            tail += 1
            if tail == n:
                tail = 0
            count += 1
    talus = np.empty(8)
    stop = np.empty(8)
    for k in range(8):
        talus[k] = talus_axis if k < 4 else talus_diag
        stop[k] = stop_axis if k < 4 else stop_diag
    drop = np.empty(8)
    excess = np.empty(8)
    visits = 0
    moved = 0
    i_min, i_max, j_min, j_max = changed[0], changed[1], changed[2], changed[3]
    while count > 0 and visits < max_visits:
        i = np.int64(qi[head])
        j = np.int64(qj[head])
        head += 1
        if head == n:
            head = 0
        count -= 1
        inq[i * ny + j] = False
        visits += 1
        zc = z[i, j]
        unstable = False
        interior = i > 0 and i < nx - 1 and j > 0 and j < ny - 1
        for k in range(8):
            ii = i + di[k]
            jj = j + dj[k]
            d = -np.inf
            if interior or (ii >= 0 and ii < nx and jj >= 0 and jj < ny):
                d = zc - z[ii, jj]
                if d - talus[k] > tol:
                    unstable = True
            drop[k] = d
        if not unstable:
            continue
        emax = 0.0
        esum = 0.0
        for k in range(8):
            e = drop[k] - stop[k]
            if e > 0.0:
                excess[k] = e
                esum += e
                if e > emax:
                    emax = e
            else:
                excess[k] = 0.0
        # Shed just enough that the steepest downhill neighbour ends at the stopping talus; with the
        # proportional sharing every other neighbour then ends at or below it (one receiver: emax / 2).
        # shed = emax / (1 + emax / esum), receiver k gets shed * excess[k] / esum: one division.
        share = emax / (esum + emax)
        given = 0.0
        for k in range(8):
            if excess[k] > 0.0:
                part = share * excess[k]
                z[i + di[k], j + dj[k]] += part
                given += part
        znew = zc - given
        z[i, j] = znew
        moved += 1
        if i - 1 < i_min:
            i_min = i - 1
        if i + 1 > i_max:
            i_max = i + 1
        if j - 1 < j_min:
            j_min = j - 1
        if j + 1 > j_max:
            j_max = j + 1
        for k in range(8):
            ii = i + di[k]
            jj = j + dj[k]
            if drop[k] == -np.inf:
                continue
            # Receivers always; others only if now too steep towards the lowered cell (the
            # opposite direction has the same talus as k).
            if excess[k] > 0.0 or z[ii, jj] - znew - talus[k] > tol:
                cc = ii * ny + jj
                if not inq[cc]:
                    inq[cc] = True
                    qi[tail] = ii
                    qj[tail] = jj
                    tail += 1
                    if tail == n:
                        tail = 0
                    count += 1
    changed[0] = max(i_min, 0)
    changed[1] = min(i_max, nx - 1)
    changed[2] = max(j_min, 0)
    changed[3] = min(j_max, ny - 1)
    return moved, count


def _empty_box() -> np.ndarray:
    # (i_min, i_max, j_min, j_max), inclusive; empty until widened.
    return np.array([2**62, -1, 2**62, -1], dtype=np.int64)


def relax(
    z: np.ndarray,
    seeds: np.ndarray,
    *,
    resolution_m: float,
    repose_angle_rad: float,
    tol_m: float = 2.5e-4,
    stop_margin_rad: float = STOP_MARGIN_RAD,
    max_visits: int = 50_000_000,
    changed: np.ndarray | None = None,
) -> int:
    """Relax ``z`` (float64, C-contiguous, modified in place) from the flat cell indices ``seeds``.

    Args:
        z: Heights [m], shape ``(nx, ny)``, float64.
        seeds: Flat indices (``i * ny + j``) of cells whose heights changed.
        resolution_m: Cell edge length dx [m].
        repose_angle_rad: Angle of repose theta [rad].
        tol_m: Allowed talus excess [m]; 2.5e-4 m at 0.2 m cells is under 0.1 degree of slope.
        stop_margin_rad: Avalanches stop this far below the repose angle [rad].
        max_visits: Safety bound on cell visits (never reached in practice).
        changed: Optional int64 ``(i_min, i_max, j_min, j_max)`` (inclusive), widened in place to
            cover every cell whose height changed.

    Returns:
        The number of cells that shed material.
    """
    if z.dtype != np.float64 or not z.flags.c_contiguous:
        raise ValueError("relax needs a C-contiguous float64 height array")
    ta, td = talus_heights(resolution_m, repose_angle_rad)
    sa, sd = talus_heights(resolution_m, max(repose_angle_rad - stop_margin_rad, 0.0))
    seeds = np.ascontiguousarray(seeds, dtype=np.int64).reshape(-1)
    box = _empty_box() if changed is None else changed
    moved, left = _relax_kernel(z, seeds, ta, td, sa, sd, float(tol_m), int(max_visits), _DI, _DJ, box)
    if left:
        raise RuntimeError(f"relaxation did not converge within {max_visits} cell visits")
    return int(moved)


def relax_all(z: np.ndarray, *, resolution_m: float, repose_angle_rad: float, **options) -> int:
    """Relax every cell of ``z`` in place (initial piles); see :func:`relax`."""
    seeds = np.arange(z.size, dtype=np.int64)
    return relax(z, seeds, resolution_m=resolution_m, repose_angle_rad=repose_angle_rad, **options)


@nb.njit(cache=True)
def _prolong(z, dzc, f, seeds, changed):  # pragma: no cover - numba
    """Add the coarse change ``dzc`` to the fine heights ``z``, block by block and exact in volume.

    A gain is shared evenly over the block's f x f cells, and so is a loss where every cell of the
    block stays above ground (the block keeps its own slope: an undercut face retreats parallel to
    itself, and the fine level only mends the steps between blocks); elsewhere a loss is taken in
    proportion to the cells' heights, so no cell goes below ground. Writes the fine cells of
    changed blocks (dilated by one block) into ``seeds``; returns their count. Widens ``changed``
    (fine cells, inclusive) to the blocks it changed.
    """
    nxc, nyc = dzc.shape
    ny = z.shape[1]
    mark = np.zeros((nxc, nyc), dtype=np.bool_)
    for bi in range(nxc):
        for bj in range(nyc):
            d = dzc[bi, bj]
            if d == 0.0:
                continue
            changed[0] = min(changed[0], bi * f)
            changed[1] = max(changed[1], bi * f + f - 1)
            changed[2] = min(changed[2], bj * f)
            changed[3] = max(changed[3], bj * f + f - 1)
            if d > 0.0:
                for a in range(f):
                    for b in range(f):
                        z[bi * f + a, bj * f + b] += d
            else:
                total = 0.0
                low = np.inf
                for a in range(f):
                    for b in range(f):
                        h = z[bi * f + a, bj * f + b]
                        total += h
                        low = min(low, h)
                if low + d >= 0.0:
                    # A uniform loss keeps the block's own slope (a face retreats parallel to itself),
                    # so the fine level only mends the steps between blocks.
                    for a in range(f):
                        for b in range(f):
                            z[bi * f + a, bj * f + b] += d
                elif total > 0.0:
                    scale = max(1.0 + d * f * f / total, 0.0)
                    for a in range(f):
                        for b in range(f):
                            z[bi * f + a, bj * f + b] *= scale
            for da in range(-1, 2):
                for db in range(-1, 2):
                    ii = bi + da
                    jj = bj + db
                    if ii >= 0 and ii < nxc and jj >= 0 and jj < nyc:
                        mark[ii, jj] = True
    count = 0
    for bi in range(nxc):
        for bj in range(nyc):
            if mark[bi, bj]:
                for a in range(f):
                    for b in range(f):
                        seeds[count] = (bi * f + a) * ny + bj * f + b
                        count += 1
    return count


class BlockLevels:
    """Block means of a height grid at the coarse factors of :func:`relax_multilevel`, kept in step
    with the grid incrementally.

    Averaging the whole 300 x 300 grid at every level and every scoop cost more than the coarse
    relaxations themselves, while a scoop changes a few thousand cells. Each level keeps its means
    and a box of fine cells changed since they were computed; :meth:`means` recomputes the blocks
    under that box only, with the same arithmetic as a full average, so the means are bit for bit
    those of the full grid (a restored or fresh :class:`BlockLevels` continues identically).

    Args:
        z: The heights [m] the levels follow, shape ``(nx, ny)``.
        factors: Block factors; those that do not divide the grid are skipped.
    """

    def __init__(self, z: np.ndarray, factors: tuple[int, ...] = (6, 3)):
        nx, ny = z.shape
        self.shape = (nx, ny)
        self.factors = self.usable(factors, nx, ny)
        self._means = {f: _block_mean(z, f) for f in self.factors}
        self._dirty = {f: _empty_box() for f in self.factors}

    @staticmethod
    def usable(factors: tuple[int, ...], nx: int, ny: int) -> tuple[int, ...]:
        """The factors that divide an ``nx x ny`` grid."""
        return tuple(int(f) for f in factors if nx % f == 0 and ny % f == 0)

    def mark(self, box: tuple[int, int, int, int] | np.ndarray) -> None:
        """Record that fine cells in ``(i0, i1, j0, j1)`` (inclusive) changed."""
        i0, i1, j0, j1 = (int(v) for v in box)
        if i1 < i0 or j1 < j0:
            return
        for d in self._dirty.values():
            d[0], d[1] = min(d[0], i0), max(d[1], i1)
            d[2], d[3] = min(d[2], j0), max(d[3], j1)

    def means(self, z: np.ndarray, f: int) -> np.ndarray:
        """The block means of ``z`` at factor ``f``, brought up to date (the cached array itself)."""
        d = self._dirty[f]
        if d[1] >= d[0] and d[3] >= d[2]:
            _block_mean_into(z, f, self._means[f], d[0] // f, d[1] // f + 1, d[2] // f, d[3] // f + 1)
            d[:] = _empty_box()
        return self._means[f]


def relax_multilevel(
    z: np.ndarray,
    box: tuple[int, int, int, int],
    *,
    resolution_m: float,
    repose_angle_rad: float,
    factors: tuple[int, ...] = (6, 3),
    presmooth: float = 0.0,
    tol_m: float = 2.5e-4,
    stop_margin_rad: float = STOP_MARGIN_RAD,
    levels: BlockLevels | None = None,
) -> int:
    """Relax ``z`` in place after a change inside the cell box ``(i0, i1, j0, j1)`` (inclusive).

    Coarse levels (block factors ``factors``, skipped where the grid does not divide) carry the long
    transport; the fine level guarantees the talus everywhere. ``presmooth`` > 0 first runs a bounded
    fine pass (that many visits per box cell). ``levels`` (a :class:`BlockLevels` of ``z`` with the
    same factors, up to date before the change in ``box``) supplies the block means without
    averaging the whole grid and is kept up to date. Returns the fine-level shed count.
    """
    i0, i1, j0, j1 = (int(v) for v in box)
    nx, ny = z.shape
    if levels is None:
        levels = BlockLevels(z, factors)
    elif levels.shape != (nx, ny) or levels.factors != BlockLevels.usable(factors, nx, ny):
        raise ValueError("levels do not match the grid or the factors")
    else:
        levels.mark((i0, i1, j0, j1))
    fine_seeds = [_box_seeds(i0, i1, j0, j1, ny)]
    if presmooth > 0:
        # Pre-smoothing: a bounded fine pass that knocks down the cut's own walls, so the coarse
        # levels see the slide, not the slot.
        ta, td = talus_heights(resolution_m, repose_angle_rad)
        sa, sd = talus_heights(resolution_m, max(repose_angle_rad - stop_margin_rad, 0.0))
        changed = _empty_box()
        _relax_kernel(
            z, fine_seeds[0], ta, td, sa, sd, float(tol_m), int(presmooth * fine_seeds[0].size), _DI, _DJ,
            changed,
        )
        levels.mark(changed)
    seeds = np.empty(nx * ny, dtype=np.int64)
    for f in levels.factors:
        zc = levels.means(z, f)
        before = zc.copy()
        cs = _box_seeds(
            max(i0 // f - 1, 0),
            min(i1 // f + 1, nx // f - 1),
            max(j0 // f - 1, 0),
            min(j1 // f + 1, ny // f - 1),
            ny // f,
        )
        relax(
            zc,
            cs,
            resolution_m=resolution_m * f,
            repose_angle_rad=repose_angle_rad,
            tol_m=tol_m * f,
            stop_margin_rad=stop_margin_rad,
        )
        changed = _empty_box()
        count = _prolong(z, zc - before, f, seeds, changed)
        # The relaxed means are no longer the block means of z: every level recomputes the blocks.
        levels.mark(changed)
        fine_seeds.append(seeds[:count].copy())
    changed = _empty_box()
    moved = relax(
        z,
        np.concatenate(fine_seeds),
        resolution_m=resolution_m,
        repose_angle_rad=repose_angle_rad,
        tol_m=tol_m,
        stop_margin_rad=stop_margin_rad,
        changed=changed,
    )
    levels.mark(changed)
    return moved


@nb.njit(cache=True)
def _block_mean_into(z, f, out, bi0, bi1, bj0, bj1):  # pragma: no cover - numba
    # Blocks [bi0, bi1) x [bj0, bj1) of ``out``. Row by row, block by block: the same summation
    # order per block as a flat i, j sweep, without an integer division per cell.
    bi1 = min(bi1, out.shape[0])
    bj1 = min(bj1, out.shape[1])
    inv = f * f
    for bi in range(bi0, bi1):
        for bj in range(bj0, bj1):
            acc = 0.0
            for a in range(f):
                for b in range(f):
                    acc += z[bi * f + a, bj * f + b]
            out[bi, bj] = acc / inv


def _block_mean(z: np.ndarray, f: int) -> np.ndarray:
    out = np.empty((z.shape[0] // f, z.shape[1] // f))
    _block_mean_into(z, f, out, 0, out.shape[0], 0, out.shape[1])
    return out


def _box_seeds(i0: int, i1: int, j0: int, j1: int, ny: int) -> np.ndarray:
    if i1 < i0 or j1 < j0:
        return np.zeros(0, dtype=np.int64)
    ii, jj = np.meshgrid(np.arange(i0, i1 + 1), np.arange(j0, j1 + 1), indexing="ij")
    return (ii * ny + jj).ravel()


def max_slope_excess_deg(z: np.ndarray, *, resolution_m: float, repose_angle_rad: float) -> float:
    """Largest slope over the eight neighbour directions minus the repose angle [deg] (<= 0 if stable)."""
    z = np.ascontiguousarray(z, dtype=np.float64)
    worst = -math.inf
    for k in range(8):
        di, dj = int(_DI[k]), int(_DJ[k])
        dist = resolution_m * (math.sqrt(2.0) if k >= 4 else 1.0)
        a = z[max(0, -di) : z.shape[0] - max(0, di), max(0, -dj) : z.shape[1] - max(0, dj)]
        b = z[max(0, di) : z.shape[0] - max(0, -di) or None, max(0, dj) : z.shape[1] - max(0, -dj) or None]
        drop = float(np.max(a - b))
        worst = max(worst, math.degrees(math.atan(drop / dist)))
    return worst - math.degrees(repose_angle_rad)
