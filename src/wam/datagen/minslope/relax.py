"""Mass-conserving avalanche relaxation of a height field to the angle of repose.

Thermal erosion (Musgrave, Kolb & Mace 1989) with eight neighbours and a distance-scaled talus:
wherever the drop from a cell to a neighbour exceeds ``dist * tan(theta)`` (``dist`` = dx on the
axes, sqrt(2) dx on the diagonals), the cell sheds material to its downhill neighbours in proportion
to their excess, just enough that its steepest neighbour would end at the talus. Material only moves
between cells of equal area, and what a cell sheds is the exact sum of what its neighbours receive,
so the total volume is invariant (to rounding, 1e-15 relative).

**One angle.** Avalanches start above theta and stop at theta: every slope that moved ends at the
material's angle of repose (within ``tol_m``, 0.07 degrees at the default), at any grid spacing.
A vertical step collapses to a theta slope whose toe advance is the analytic one. Piles are built a
little below theta (:mod:`.piles`), as poured piles stand, so a cut starts a local slide rather than
a regrade of the whole face.

**Synchronous updates.** Each round computes every unstable cell's shed from the heights at the start
of the round and applies all of them together (Jacobi, not in-place Gauss-Seidel), so the result does
not depend on the order in which cells are visited: a problem symmetric under a mirror or a quarter
turn gives a result with the same symmetry (to rounding). A receiver fed by several donors in one round
takes from each the share divided by their number: a pit fed from all sides at once fills instead of
overshooting into a mound.

**Grid convergence.** Against the same cut at 0.05 m, the change delta_h at 0.2 and 0.1 m differs by
1.2 % and 0.35 % of the cut volume (L1, docs/physics.md). Coarse-grid acceleration changed the answer
(block-averaged levels moved 11 % more material than the fine grid; a coarse predictor with this
scheme still differed from it by 6-19 % of the loaded volume), so every answer is the fine grid's.

**Anisotropy.** With eight directions the stable slope of a plane depends on its azimuth: a plane at
azimuth phi is stable up to ``arctan(tan(theta) / cos(phi'))``, phi' its angle to the nearest axis or
diagonal, so theta on the axes and diagonals and up to about theta + 2 degrees at 22.5 degrees.

The kernel keeps a worklist of cells to check, seeded with the cells a scoop touched: only the
avalanche front is visited, never the whole grid. A round's next worklist is every cell within one
cell of a donor (a donor sank, its receivers rose: nothing else changed), so when it drains every
cell has been checked since its last change: no slope in any of the eight directions exceeds the
talus by more than ``tol_m``. The grid's edge is a mirror (a neighbour outside is the cell's image
inside): nothing crosses it, so the volume inside the grid is conserved, and a problem uniform along
an edge stays uniform up to it.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "STOP_MARGIN_RAD",
    "max_slope_excess_deg",
    "relax",
    "relax_all",
    "relax_box",
    "talus_heights",
]

# Poured piles stand this far below the repose angle (the dynamic angle of repose of dry granular
# media is about a degree below the static one); :mod:`.piles` builds them there.
STOP_MARGIN_RAD = math.radians(1.0)

# Height tolerance per metre of cell edge: 2.5e-4 m at 0.2 m cells, under 0.1 degree of slope.
_TOL_PER_M = 1.25e-3

# Neighbour offsets: 4 axis neighbours then 4 diagonals.
_DI = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DJ = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


def talus_heights(resolution_m: float, repose_angle_rad: float) -> tuple[float, float]:
    """Largest stable height drop to an axis and to a diagonal neighbour [m]."""
    t = math.tan(repose_angle_rad)
    return resolution_m * t, math.sqrt(2.0) * resolution_m * t


@nb.njit(cache=True)
def _relax_kernel(z, seeds, talus_axis, talus_diag, tol, max_visits, di, dj, changed):  # pragma: no cover
    # ``changed`` (i_min, i_max, j_min, j_max) is widened to every cell whose height changed.
    # Cells are flat indices into ``zf``; only cells on the grid's edge need (i, j) (the mirror),
    # the others reach their neighbours by fixed offsets, with no division per visit.
    # The floating-point operations and their order are part of the answer (a sum is rounded in
    # the order its terms arrive): receivers take their parts in donor order, and the worklist
    # order is the seeds' then each donor's cell and its neighbours in offset order.
    nx, ny = z.shape
    n = nx * ny
    zf = z.reshape(n)
    offset = np.empty(8, dtype=np.int64)
    talus = np.empty(8)
    for k in range(8):
        offset[k] = di[k] * ny + dj[k]
        talus[k] = talus_axis if k < 4 else talus_diag
    edge = np.zeros(n, dtype=np.bool_)
    for i in range(nx):
        edge[i * ny] = True
        edge[i * ny + ny - 1] = True
    for j in range(ny):
        edge[j] = True
        edge[(nx - 1) * ny + j] = True
    stamp = np.full(n, -1, dtype=np.int32)  # round in which a cell was last queued
    shed = np.zeros(n, dtype=np.bool_)  # cells that shed at least once
    active = np.empty(n, dtype=np.int64)
    queued = np.empty(n, dtype=np.int64)
    donors = np.empty(n, dtype=np.int64)
    parts = np.empty((n, 8))  # a donor's part per direction (0 where it gives nothing)
    # Parts a cell receives in the current round, and the previous round's counts: a cell counted
    # in round t was queued in round t and is visited in round t + 1, which clears it for t + 2.
    feeders = np.zeros(n, dtype=np.int32)
    spent = np.zeros(n, dtype=np.int32)
    near = np.empty(9, dtype=np.int64)
    na = 0
    for k in range(seeds.shape[0]):
        c = seeds[k]
        if c >= 0 and c < n and stamp[c] != 0:
            stamp[c] = 0
            active[na] = c
            na += 1
    # Seeds in index order: every later order follows from the heights, so the same seed set gives
    # the same result to the bit, whatever order the caller listed it in.
    active[:na].sort()
    visits = 0
    sheds = 0
    rnd = 0
    while na > 0 and visits < max_visits:
        rnd += 1
        visits += na
        # Every shed of the round from the heights at its start (without branches on the sign of
        # each drop: max(e, 0) adds exactly what the branch would).
        nd = 0
        for a in range(na):
            c = active[a]
            spent[c] = 0
            zc = zf[c]
            emax = 0.0
            esum = 0.0
            on_edge = edge[c]
            if on_edge:
                i = c // ny
                j = c - i * ny
                for k in range(8):
                    # The edge is a mirror: the neighbour outside is the cell's image inside.
                    r = min(max(i + di[k], 0), nx - 1) * ny + min(max(j + dj[k], 0), ny - 1)
                    e = zc - zf[r] - talus[k]
                    p = max(e, 0.0)
                    esum += p
                    emax = max(emax, e)
                    parts[nd, k] = p
            else:
                for k in range(8):
                    e = zc - zf[c + offset[k]] - talus[k]
                    p = max(e, 0.0)
                    esum += p
                    emax = max(emax, e)
                    parts[nd, k] = p
            if emax <= tol:
                continue
            # Shed just enough that the steepest downhill neighbour would end at the talus; with the
            # proportional sharing every other one then ends at or below it (one receiver: emax / 2).
            share = emax / (esum + emax)
            if on_edge:
                for k in range(8):
                    p = parts[nd, k]
                    if p > 0.0:
                        parts[nd, k] = p * share
                        feeders[min(max(i + di[k], 0), nx - 1) * ny + min(max(j + dj[k], 0), ny - 1)] += 1
            else:
                for k in range(8):
                    p = parts[nd, k]
                    if p > 0.0:
                        parts[nd, k] = p * share
                        feeders[c + offset[k]] += 1
            donors[nd] = c
            nd += 1
        # Apply them together, donor by donor, and queue each donor's cell and its neighbours for
        # the next round (its receivers among them: nothing else changed).
        nq = 0
        for a in range(nd):
            c = donors[a]
            on_edge = edge[c]
            given = 0.0
            if on_edge:
                i = c // ny
                j = c - i * ny
                for k in range(8):
                    p = parts[a, k]
                    if p > 0.0:
                        r = min(max(i + di[k], 0), nx - 1) * ny + min(max(j + dj[k], 0), ny - 1)
                        p = p / feeders[r]
                        zf[r] += p
                        given += p
            else:
                for k in range(8):
                    p = parts[a, k]
                    if p > 0.0:
                        r = c + offset[k]
                        p = p / feeders[r]
                        zf[r] += p
                        given += p
            zf[c] -= given
            shed[c] = True
            m = 1
            near[0] = c
            if on_edge:
                i = c // ny
                j = c - i * ny
                for k in range(8):
                    ii = i + di[k]
                    jj = j + dj[k]
                    if ii >= 0 and ii < nx and jj >= 0 and jj < ny:
                        near[m] = ii * ny + jj
                        m += 1
            else:
                for k in range(8):
                    near[m] = c + offset[k]
                    m += 1
            for q in range(m):
                cc = near[q]
                if stamp[cc] != rnd:
                    stamp[cc] = rnd
                    queued[nq] = cc
                    nq += 1
        sheds += nd
        feeders, spent = spent, feeders
        active, queued = queued, active
        na = nq
    # What changed: the donors and the ring around them.
    i_min, i_max, j_min, j_max = changed[0], changed[1], changed[2], changed[3]
    for c in range(n):
        if shed[c]:
            i = c // ny
            j = c - i * ny
            i_min = min(i_min, i - 1)
            i_max = max(i_max, i + 1)
            j_min = min(j_min, j - 1)
            j_max = max(j_max, j + 1)
    changed[0] = max(i_min, 0)
    changed[1] = min(i_max, nx - 1)
    changed[2] = max(j_min, 0)
    changed[3] = min(j_max, ny - 1)
    return sheds, na


def _empty_box() -> np.ndarray:
    # (i_min, i_max, j_min, j_max), inclusive; empty until widened.
    return np.array([2**62, -1, 2**62, -1], dtype=np.int64)


def relax(
    z: np.ndarray,
    seeds: np.ndarray,
    *,
    resolution_m: float,
    repose_angle_rad: float,
    tol_m: float | None = None,
    max_visits: int = 500_000_000,
    changed: np.ndarray | None = None,
) -> int:
    """Relax ``z`` (float64, C-contiguous, modified in place) from the flat cell indices ``seeds``.

    Cells outside ``seeds`` must be stable to start with (a relaxed terrain); they are visited only
    when an avalanche reaches them.

    Args:
        z: Heights [m], shape ``(nx, ny)``, float64.
        seeds: Flat indices (``i * ny + j``) of the cells that may be unstable: those whose heights
            changed and their neighbours.
        resolution_m: Cell edge length dx [m].
        repose_angle_rad: Angle of repose theta [rad].
        tol_m: Allowed talus excess [m]; default ``1.25e-3 * resolution_m`` (2.5e-4 m at 0.2 m),
            under 0.1 degree of slope at any spacing.
        max_visits: Safety bound on cell visits (never reached in practice).
        changed: Optional int64 ``(i_min, i_max, j_min, j_max)`` (inclusive), widened in place to
            cover every cell whose height changed.

    Returns:
        The number of sheds (a cell shedding in a round counts once).
    """
    if z.dtype != np.float64 or not z.flags.c_contiguous:
        raise ValueError("relax needs a C-contiguous float64 height array")
    ta, td = talus_heights(resolution_m, repose_angle_rad)
    tol = _TOL_PER_M * resolution_m if tol_m is None else float(tol_m)
    seeds = np.ascontiguousarray(seeds, dtype=np.int64).reshape(-1)
    box = _empty_box() if changed is None else changed
    moved, left = _relax_kernel(z, seeds, ta, td, tol, int(max_visits), _DI, _DJ, box)
    if left:
        raise RuntimeError(f"relaxation did not converge within {max_visits} cell visits")
    return int(moved)


def relax_all(z: np.ndarray, *, resolution_m: float, repose_angle_rad: float, **options) -> int:
    """Relax every cell of ``z`` in place (initial piles); see :func:`relax`."""
    seeds = np.arange(z.size, dtype=np.int64)
    return relax(z, seeds, resolution_m=resolution_m, repose_angle_rad=repose_angle_rad, **options)


def relax_box(
    z: np.ndarray, box: tuple[int, int, int, int], *, resolution_m: float, repose_angle_rad: float, **options
) -> int:
    """Relax ``z`` in place after a change inside the cell box ``(i0, i1, j0, j1)`` (inclusive);
    see :func:`relax`. The box and the ring of cells around it are checked first."""
    nx, ny = z.shape
    i0, i1, j0, j1 = (int(v) for v in box)
    seeds = _box_seeds(max(i0 - 1, 0), min(i1 + 1, nx - 1), max(j0 - 1, 0), min(j1 + 1, ny - 1), ny)
    return relax(z, seeds, resolution_m=resolution_m, repose_angle_rad=repose_angle_rad, **options)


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
