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
    "SCHEMA_VERSION",
    "SPLIT_NAMES",
    "WRITER_ARRAYS",
    "ArraySpec",
    "array_shape",
]

# 2.0: every chunk carries a crc32c checksum, every committed chunk is written (none left to the fill
# value) and each sample has a content ``digest``.
SCHEMA_VERSION = "2.0"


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
    """

    name: str
    dtype: np.dtype
    dims: tuple[str, ...]
    units: str
    description: str
    fixed: tuple[tuple[str, int], ...] = ()
    flags: tuple[tuple[int, str], ...] = ()

    def attributes(self) -> dict:
        """The array's own zarr attributes: units, description and, for a coded array, its flags."""
        attrs: dict = {"units": self.units, "long_name": self.description}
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


def _spec(name, dtype, dims, units, description, fixed=()):
    return ArraySpec(name, np.dtype(dtype), dims, units, description, fixed, _FLAGS.get(name, ()))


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
