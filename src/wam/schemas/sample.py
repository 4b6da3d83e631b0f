"""The sample schema: one source of truth for the arrays of a store (one sample = one scoop).

Every domain writes these arrays, with these names, shapes, dtypes and dimension names; the
trainer and the planner read them. Bump :data:`SCHEMA_VERSION` on any change.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ARRAYS",
    "CONTENT_ARRAYS",
    "COORDINATES",
    "SCHEMA_VERSION",
    "SPLIT_NAMES",
    "WRITER_ARRAYS",
    "ArraySpec",
    "array_shape",
]

# 2.0: every chunk carries a crc32c checksum, every committed chunk is written (none left to the fill
# value) and each sample has a content ``digest``.
# 3.0: flat, netCDF-serialisable root attributes; the norm accumulator in ``stats.json``; ``x``/``y``
# coordinate arrays in metres; UDUNITS unit strings.
SCHEMA_VERSION = "3.0"


@dataclass(frozen=True)
class ArraySpec:
    """One array of the schema.

    Attributes:
        name: Array name in the store.
        dtype: numpy dtype of the stored values.
        dims: Dimension names, sample axis first; ``"x"``/``"y"`` have R cells each.
        fixed: Sizes of dimensions that do not depend on R (``{"component": 3}``).
        units: Physical units of the values.
        description: What the array holds.
        flags: ``(value, meaning)`` pairs of a coded array (stored as CF ``flag_values`` and
            ``flag_meanings`` attributes).
        columns: ``(name, units)`` of each entry of the last axis, for an array whose columns have
            different units (``roi_pose``): stored as ``column_names`` and ``column_units`` instead of
            one ``units``, since no UDUNITS string covers metres and radians together.
    """

    name: str
    dtype: np.dtype
    dims: tuple[str, ...]
    units: str
    description: str
    fixed: tuple[tuple[str, int], ...] = ()
    flags: tuple[tuple[int, str], ...] = ()
    columns: tuple[tuple[str, str], ...] = ()

    def attributes(self) -> dict:
        """The array's own zarr attributes: units, description and, for a coded array, its flags."""
        if self.columns:
            attrs: dict = {
                "long_name": self.description,
                "column_names": " ".join(n for n, _ in self.columns),
                "column_units": " ".join(u for _, u in self.columns),
            }
        else:
            attrs = {"units": self.units, "long_name": self.description}
        if self.flags:
            attrs["flag_values"] = [v for v, _ in self.flags]
            attrs["flag_meanings"] = " ".join(m for _, m in self.flags)
        return attrs


_FLAGS = {
    "sweep": ((0, "outside_sweep"), (1, "swept")),
    "valid": ((0, "invalid"), (1, "valid")),
    "volume_valid": ((0, "unlabelled"), (1, "labelled")),
    "split": ((0, "train"), (1, "val"), (2, "test")),
}


_COLUMNS = {"roi_pose": (("x", "m"), ("y", "m"), ("heading", "rad"))}


def _spec(name, dtype, dims, units, description, fixed=()):
    return ArraySpec(
        name, np.dtype(dtype), dims, units, description, fixed, _FLAGS.get(name, ()), _COLUMNS.get(name, ())
    )


ARRAYS: dict[str, ArraySpec] = {
    s.name: s
    for s in (
        _spec("height", "float32", ("sample", "x", "y"), "m",
              "pre-scoop terrain height H_t in the ROI frame, metres above ground; NaN where invalid"),
        _spec("normals", "float32", ("sample", "component", "x", "y"), "1",
              "unit surface normals (nx, ny, nz) of height in the ROI frame; NaN where invalid",
              (("component", 3),)),
        _spec("sweep", "uint8", ("sample", "x", "y"), "1", "swept-area mask m_t of the bucket trajectory"),
        _spec("dig_depth", "float32", ("sample", "x", "y"), "m",
              "dig-depth map d_t: initial height minus lowest cutting-edge height, >= 0, "
              "0 outside the sweep"),
        _spec("delta_h", "float32", ("sample", "x", "y"), "m",
              "signed terrain change H_{t+1} - H_t; NaN where invalid"),
        _spec("valid", "uint8", ("sample", "x", "y"), "1",
              "valid-pixel mask M_p (observed before and after)"),
        _spec("volume", "float32", ("sample",), "m^3", "loaded volume V_t (0 where volume_valid is 0)"),
        _spec("volume_valid", "uint8", ("sample",), "1", "r_i: the sample has a loaded-volume label"),
        _spec("action", "float32", ("sample", "action_dim"), "1",
              "normalized action in [-1,1]^7 (NaN where the domain has none)", (("action_dim", 7),)),
        _spec("episode", "int32", ("sample",), "1",
              "grouping unit: episode, pile, sequence or loading event"),
        _spec("step", "int32", ("sample",), "1", "scoop index within the episode"),
        _spec("remaining_ratio", "float32", ("sample",), "1",
              "rho_t, remaining / initial pile volume before the scoop (NaN if unknown)"),
        _spec("roi_pose", "float32", ("sample", "pose"), "m, m, rad",
              "x, y and heading of the ROI frame in the world", (("pose", 3),)),
        _spec("split", "uint8", ("sample",), "1", "0 train, 1 val, 2 test; group-disjoint"),
        _spec("digest", "uint64", ("sample",), "1",
              "content digest of the sample (blake2b, 8 bytes, of every array but episode, step, split and "
              "digest): equal digests are the same scoop"),
    )
}

# Coordinate arrays of the ROI axes: cell centres in the ROI frame (the world frame for Global-60),
# written once at store creation so xarray labels ``x`` and ``y`` in metres.
COORDINATES: dict[str, ArraySpec] = {
    "x": ArraySpec("x", np.dtype("float64"), ("x",), "m",
                   "x of the cell centre in the ROI frame (along the approach heading)"),
    "y": ArraySpec("y", np.dtype("float64"), ("y",), "m",
                   "y of the cell centre in the ROI frame (to the left of the approach heading)"),
}

# Arrays the store writer derives (an episode never gives them).
WRITER_ARRAYS: tuple[str, ...] = ("split", "digest")
# Arrays whose bytes make up a sample's content (its ``digest``): not its ids, split or digest.
CONTENT_ARRAYS: tuple[str, ...] = tuple(n for n in ARRAYS if n not in ("episode", "step", *WRITER_ARRAYS))

SPLIT_NAMES = ("train", "val", "test")


def array_shape(spec: ArraySpec, n: int, roi_cells: int) -> tuple[int, ...]:
    """Shape of ``spec`` for ``n`` samples on an R x R grid (R = ``roi_cells``)."""
    fixed = dict(spec.fixed)
    sizes = {"sample": n, "x": roi_cells, "y": roi_cells, **fixed}
    return tuple(sizes[d] for d in spec.dims)
