"""The strip the cutting edge sweeps along a scoop path: its cells, and the terrain above the edge.

Every cell whose centre lies in the strip from the cutting start b to the cutting end c, the edge's
width across, lies under the edge at the edge height there (linear along the path, tilted with the
machine's roll, never below ground). :func:`strip_cut` measures the terrain above the edge per path
segment (or cuts it down, for a simulator that removes it); :func:`swept_volumes` is the swept
volume G(H, a) of a batch of shared scoop paths (:mod:`wam.geometry.scoop_path`), the quantity every
domain's scoop choice and the admissibility rules compare against the bucket's capacity.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from wam.geometry.bucket import Bucket
from wam.geometry.grid import HeightGrid
from wam.geometry.scoop_path import ScoopProfiles

__all__ = ["strip_box", "strip_cut", "swept_volumes"]


@nb.njit(cache=True)
def strip_box(nx, ny, x0, y0, res, bx, by, ux, uy, s0, s1, half_w):  # pragma: no cover - numba
    """Cell index box ``(i0, i1, j0, j1)`` (inclusive, clipped to the grid) of the strip from s0 to s1."""
    xs = np.empty(4)
    ys = np.empty(4)
    lx, ly = -uy, ux
    m = 0
    for s in (s0, s1):
        for l in (-half_w, half_w):
            xs[m] = bx + s * ux + l * lx
            ys[m] = by + s * uy + l * ly
            m += 1
    i0 = max(math.floor((xs.min() - x0) / res), 0)
    i1 = min(math.floor((xs.max() - x0) / res), nx - 1)
    j0 = max(math.floor((ys.min() - y0) / res), 0)
    j1 = min(math.floor((ys.max() - y0) / res), ny - 1)
    return i0, i1, j0, j1


@nb.njit(cache=True)
def strip_cut(
    z, x0, y0, res, bx, by, ux, uy, s_prof, edge_prof, tanroll_prof, nf, half_w, write, bin_vol
):  # pragma: no cover - numba
    """Cut (``write``) or measure the strip; per-segment volumes into ``bin_vol`` [m^3]; returns total."""
    nx, ny = z.shape
    s0 = s_prof[0]
    s1 = s_prof[nf - 1]
    i0, i1, j0, j1 = strip_box(nx, ny, x0, y0, res, bx, by, ux, uy, s0, s1, half_w)
    area = res * res
    total = 0.0
    for g in range(nf - 1):
        bin_vol[g] = 0.0
    for i in range(i0, i1 + 1):
        cx = x0 + (i + 0.5) * res - bx
        # The strip's cells of this row form one run of j: bound it analytically (a cell of margin
        # against rounding) instead of testing the whole bounding box; the exact tests below decide.
        cy_lo = -np.inf
        cy_hi = np.inf
        if abs(uy) > 1e-12:
            a = (s0 - cx * ux) / uy
            b = (s1 - cx * ux) / uy
            cy_lo = max(cy_lo, min(a, b))
            cy_hi = min(cy_hi, max(a, b))
        if abs(ux) > 1e-12:
            a = (-half_w + cx * uy) / ux
            b = (half_w + cx * uy) / ux
            cy_lo = max(cy_lo, min(a, b))
            cy_hi = min(cy_hi, max(a, b))
        ja = j0
        jb = j1
        if cy_lo > -np.inf:
            ja = max(j0, math.floor((cy_lo + by - y0) / res - 0.5) - 1)
        if cy_hi < np.inf:
            jb = min(j1, math.ceil((cy_hi + by - y0) / res - 0.5) + 1)
        lo = -1
        for j in range(ja, jb + 1):
            cy = y0 + (j + 0.5) * res - by
            s = cx * ux + cy * uy
            if s < s0 or s > s1:
                continue
            l = -cx * uy + cy * ux
            if l < -half_w or l > half_w:
                continue
            # lo = min(last frame with s_prof <= s, nf - 2), as a bisection finds it; along a row s
            # moves by less than a frame per cell, so a short walk from the previous cell's lo does.
            if lo < 0 or nf < 3:
                lo = 0
                hi = nf - 1
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    if s_prof[mid] <= s:
                        lo = mid
                    else:
                        hi = mid
            else:
                while lo > 0 and s_prof[lo] > s:
                    lo -= 1
                while lo < nf - 2 and s_prof[lo + 1] <= s:
                    lo += 1
                hi = lo + 1
            ds = s_prof[hi] - s_prof[lo]
            w = (s - s_prof[lo]) / ds if ds > 0.0 else 0.0
            ze = (1.0 - w) * edge_prof[lo] + w * edge_prof[hi]
            ze += l * ((1.0 - w) * tanroll_prof[lo] + w * tanroll_prof[hi])
            if ze < 0.0:
                ze = 0.0
            h = z[i, j]
            if h > ze:
                v = (h - ze) * area
                bin_vol[lo] += v
                total += v
                if write:
                    z[i, j] = ze
    return total


@nb.njit(cache=True)
def _swept_batch(
    z, x0, y0, res, b_xy, headings, s_all, edge_all, roll_all, n_frames, half_w, out
):  # pragma: no cover
    bins = np.empty(s_all.shape[1])
    tanroll = np.empty(s_all.shape[1])
    for k in range(b_xy.shape[0]):
        nf = n_frames[k]
        for f in range(nf):
            tanroll[f] = math.tan(roll_all[k, f])
        out[k] = strip_cut(
            z,
            x0,
            y0,
            res,
            b_xy[k, 0],
            b_xy[k, 1],
            math.cos(headings[k]),
            math.sin(headings[k]),
            s_all[k],
            edge_all[k],
            tanroll,
            nf,
            half_w,
            False,
            bins,
        )


def swept_volumes(terrain: HeightGrid, profiles: ScoopProfiles, *, bucket: Bucket) -> np.ndarray:
    """Swept volume G(H, a) of every path in ``profiles``: terrain above the cutting edge [m^3], ``(N,)``."""
    n = len(profiles)
    out = np.zeros(n)
    frames = (profiles.n_approach + profiles.n_cut + 1).astype(np.int64)
    _swept_batch(
        np.ascontiguousarray(terrain.z, dtype=np.float64),
        float(terrain.x0_m),
        float(terrain.y0_m),
        float(terrain.resolution_m),
        np.ascontiguousarray(profiles.b_xy),
        np.ascontiguousarray(profiles.physical[:, 0]),
        profiles.s_m,
        profiles.edge_z_m,
        profiles.machine_roll_rad,
        frames,
        0.5 * bucket.outer_width_m,
        out,
    )
    return out
