"""Unit surface normals of a height map by finite differences."""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["surface_normals"]


@njit(cache=True)
def _normals(h, res, out):
    nb, nx, ny = h.shape
    for b in range(nb):
        for i in range(nx):
            for j in range(ny):
                c = h[b, i, j]
                if not np.isfinite(c):
                    out[b, 0, i, j] = np.nan
                    out[b, 1, i, j] = np.nan
                    out[b, 2, i, j] = np.nan
                    continue
                # Central where both neighbours hold data, one-sided next to a border or a NaN cell,
                # flat where neither does (an isolated cell has no measurable slope).
                lo = h[b, i - 1, j] if i > 0 else np.nan
                hi = h[b, i + 1, j] if i < nx - 1 else np.nan
                if np.isfinite(lo) and np.isfinite(hi):
                    dx = (hi - lo) / (2.0 * res)
                elif np.isfinite(hi):
                    dx = (hi - c) / res
                elif np.isfinite(lo):
                    dx = (c - lo) / res
                else:
                    dx = 0.0
                lo = h[b, i, j - 1] if j > 0 else np.nan
                hi = h[b, i, j + 1] if j < ny - 1 else np.nan
                if np.isfinite(lo) and np.isfinite(hi):
                    dy = (hi - lo) / (2.0 * res)
                elif np.isfinite(hi):
                    dy = (hi - c) / res
                elif np.isfinite(lo):
                    dy = (c - lo) / res
                else:
                    dy = 0.0
                inv = 1.0 / np.sqrt(dx * dx + dy * dy + 1.0)
                out[b, 0, i, j] = -dx * inv
                out[b, 1, i, j] = -dy * inv
                out[b, 2, i, j] = inv


def surface_normals(height: np.ndarray, resolution_m: float) -> np.ndarray:
    """Unit normals ``(-dz/dx, -dz/dy, 1) / norm`` of ``height`` ``(R, R)`` or ``(B, R, R)``.

    Returns float32 ``(3, R, R)`` (or ``(B, 3, R, R)``) with NaN where the height is NaN. Central
    differences inside, one-sided at borders and next to invalid cells. ``resolution_m`` is the cell
    edge length [m]; axis 0 of ``height`` is x and axis 1 is y.
    """
    h = np.asarray(height, dtype=np.float64)
    single = h.ndim == 2
    if single:
        h = h[None]
    if h.ndim != 3:
        raise ValueError(f"height must be (R, R) or (B, R, R), got shape {np.shape(height)}")
    out = np.empty((h.shape[0], 3, h.shape[1], h.shape[2]), dtype=np.float32)
    _normals(np.ascontiguousarray(h), float(resolution_m), out)
    return out[0] if single else out
