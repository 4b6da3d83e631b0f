"""Height grids: a regular 2-D grid of terrain heights in a horizontal frame."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GridSpec", "HeightGrid", "workspace_grid"]

WORKSPACE_SIZE_M = 60.0
RESOLUTION_M = 0.2


@dataclass
class HeightGrid:
    """Heights ``z[i, j]`` of cells centred at ``(x0_m + (i + 0.5) res, y0_m + (j + 0.5) res)``.

    Axis 0 is x, axis 1 is y. NaN marks a cell with no data (never silently zero).

    Attributes:
        z: Heights above ground [m], shape ``(nx, ny)``.
        x0_m: x of the grid's lower-left corner [m].
        y0_m: y of the grid's lower-left corner [m].
        resolution_m: Cell edge length [m].
    """

    z: np.ndarray
    x0_m: float = 0.0
    y0_m: float = 0.0
    resolution_m: float = RESOLUTION_M

    @property
    def shape(self) -> tuple[int, int]:
        return self.z.shape  # type: ignore[return-value]

    @property
    def cell_area_m2(self) -> float:
        return self.resolution_m * self.resolution_m

    def cell_centers(self) -> tuple[np.ndarray, np.ndarray]:
        """1-D x and y coordinates of the cell centres [m]."""
        nx, ny = self.z.shape
        xs = self.x0_m + (np.arange(nx) + 0.5) * self.resolution_m
        ys = self.y0_m + (np.arange(ny) + 0.5) * self.resolution_m
        return xs, ys

    def index_of(self, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integer cell indices containing world points (may fall outside the grid)."""
        i = np.floor((np.asarray(x_m) - self.x0_m) / self.resolution_m).astype(np.int64)
        j = np.floor((np.asarray(y_m) - self.y0_m) / self.resolution_m).astype(np.int64)
        return i, j

    def copy(self) -> HeightGrid:
        return HeightGrid(self.z.copy(), self.x0_m, self.y0_m, self.resolution_m)


@dataclass(frozen=True)
class GridSpec:
    """The geometry of a :class:`HeightGrid` without its values: ``nx x ny`` cells from ``(x0_m, y0_m)``.

    Attributes:
        nx: Cells along x.
        ny: Cells along y.
        x0_m: x of the grid's lower-left corner [m].
        y0_m: y of the grid's lower-left corner [m].
        resolution_m: Cell edge length [m].
    """

    nx: int
    ny: int
    x0_m: float = 0.0
    y0_m: float = 0.0
    resolution_m: float = RESOLUTION_M

    @classmethod
    def of(cls, grid: HeightGrid | GridSpec) -> GridSpec:
        """The spec of a grid (a spec is returned unchanged)."""
        if isinstance(grid, GridSpec):
            return grid
        nx, ny = grid.z.shape
        return cls(nx, ny, grid.x0_m, grid.y0_m, grid.resolution_m)

    @classmethod
    def covering(cls, x_min_m: float, x_max_m: float, y_min_m: float, y_max_m: float, *,
                 resolution_m: float = RESOLUTION_M) -> GridSpec:
        """The smallest grid aligned to multiples of ``resolution_m`` covering a rectangle [m]."""
        i0, j0 = math.floor(x_min_m / resolution_m), math.floor(y_min_m / resolution_m)
        i1, j1 = math.ceil(x_max_m / resolution_m), math.ceil(y_max_m / resolution_m)
        return cls(max(i1 - i0, 1), max(j1 - j0, 1), i0 * resolution_m, j0 * resolution_m, resolution_m)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.nx, self.ny)

    def grid(self, z: np.ndarray) -> HeightGrid:
        """A :class:`HeightGrid` with this geometry and heights ``z``."""
        return HeightGrid(z, self.x0_m, self.y0_m, self.resolution_m)


def workspace_grid(z: np.ndarray | None = None) -> HeightGrid:
    """The MinSlope workspace Omega = [0, 60]^2 m at 0.2 m (300 x 300 cells), flat ground by default."""
    n = round(WORKSPACE_SIZE_M / RESOLUTION_M)
    if z is None:
        z = np.zeros((n, n), dtype=np.float64)
    if z.shape != (n, n):
        raise ValueError(f"workspace heights must have shape {(n, n)}, got {z.shape}")
    return HeightGrid(z, 0.0, 0.0, RESOLUTION_M)
