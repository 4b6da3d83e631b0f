"""Read-only access to the committed samples of a store."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr

from wam.errors import StoreError
from wam.schemas.sample import ARRAYS, SPLIT_NAMES, array_shape
from wam.schemas.splits import split_code
from wam.schemas.store.attributes import decode_attrs
from wam.schemas.store.integrity import arrays_of_version, check_chunks, committed_problem, locate_read_error
from wam.schemas.store.layout import (
    EPISODE_COLUMNS,
    EPISODE_GROUP,
    KNOWN_SCHEMA_VERSIONS,
    open_group,
    schema_version_problem,
)
from wam.schemas.store.remote import is_url, open_url_group

__all__ = ["SampleStore"]

class SampleStore:
    """Read-only view of the committed samples of a store (use :meth:`open`).

    Attributes:
        path: Store directory, or its URL (a store read through fsspec).
        n: Committed samples (every read is limited to ``[0:n]``).
        attrs: Group attributes (see the module docstring).
    """

    def __init__(self, path: Path | str, group: zarr.Group, attrs: dict, *,
                 exists: Callable[[str], bool] | None = None) -> None:
        self.path = path
        self._exists = exists  # tests a chunk key of a store at a URL (None: local files)
        self._group = group
        self.attrs = attrs
        committed = attrs["committed"]
        self.n = int(committed["n_samples"])
        self.n_episodes = int(committed["n_episodes"])
        self.schema_version = str(attrs.get("schema_version"))
        self._cache: dict[str, np.ndarray] = {}

    @classmethod
    def open(
        cls, path: str | os.PathLike, *, schema_versions: Sequence[str] = KNOWN_SCHEMA_VERSIONS,
        storage_options: Mapping[str, Any] | None = None,
    ) -> SampleStore:
        """Open a store; raises :class:`StoreError` naming the path when it is missing or damaged.

        ``path`` is a directory or an fsspec URL (``memory://``, ``file://``, ``s3://`` ...; see
        :mod:`wam.schemas.store.remote`; ``storage_options`` go to its filesystem). The arrays'
        metadata (dtype, shape and chunks beyond the sample axis) must match the schema;
        ``schema_versions`` lists the versions accepted (older ones only for ``wam migrate``).
        """
        exists = None
        if is_url(path):
            group, exists = open_url_group(path, storage_options=storage_options)
        else:
            path = Path(path)
            if not path.is_dir():
                raise StoreError(f"{path}: no such store directory")
            if not (path / "zarr.json").is_file():
                raise StoreError(f"{path}: zarr.json is missing; not a zarr store")
            group = open_group(path, mode="r", consolidated=True)
        attrs = decode_attrs(group.attrs)
        for key in ("schema_version", "domain", "roi_cells", "committed", "norm"):
            if key not in attrs:
                raise StoreError(f"{path}: not a wam sample store (attribute {key!r} missing)")
        version = attrs["schema_version"]
        if version not in schema_versions:
            raise StoreError(f"{path}: {schema_version_problem(version) or f'schema_version {version}'}")
        problem = committed_problem(attrs["committed"])
        if problem:
            raise StoreError(f"{path}: {problem}")
        self = cls(path, group, attrs, exists=exists)
        roi_cells, chunk = self.roi_cells, None
        for name in arrays_of_version(version):
            try:
                arr = group[name]
            except KeyError:
                raise StoreError(f"{path}: array {name!r} is missing") from None
            expected = array_shape(ARRAYS[name], self.n, roi_cells)
            tail = expected[1:]
            if arr.dtype != ARRAYS[name].dtype or tail != arr.shape[1:] or tail != arr.chunks[1:]:
                raise StoreError(
                    f"{path}: array {name!r} has dtype {arr.dtype}, shape {arr.shape}, chunks {arr.chunks}; "
                    f"the schema needs {ARRAYS[name].dtype} and (n, {', '.join(map(str, expected[1:]))}) "
                    "(run `wam validate`)"
                )
            if chunk is not None and arr.chunks[0] != chunk:
                raise StoreError(f"{path}: array {name!r} has {arr.chunks[0]} samples per chunk, not {chunk}")
            chunk = arr.chunks[0]
            if arr.shape[0] < self.n:
                raise StoreError(f"{path}: array {name!r} has {arr.shape[0]} samples, {self.n} committed")
        return self

    # ---------------------------------------------------------------- attributes

    def __len__(self) -> int:
        return self.n

    def __repr__(self) -> str:
        return (
            f"SampleStore({str(self.path)!r}, domain={self.domain!r}, n={self.n}, roi_cells={self.roi_cells})"
        )

    @property
    def domain(self) -> str:
        return str(self.attrs["domain"])

    @property
    def roi_cells(self) -> int:
        return int(self.attrs["roi_cells"])

    @property
    def resolution_m(self) -> float:
        return float(self.attrs["resolution_m"])

    @property
    def roi_size_m(self) -> float:
        return float(self.attrs["roi_size_m"])

    @property
    def bucket_capacity_m3(self) -> float | None:
        c = self.attrs.get("bucket_capacity_m3")
        return None if c is None else float(c)

    @property
    def tau_h_m(self) -> float:
        return float(self.attrs["tau_h_m"])

    @property
    def norm(self) -> dict:
        return dict(self.attrs["norm"])

    @property
    def provenance(self) -> dict:
        return dict(self.attrs.get("provenance") or {})

    @property
    def chunk_samples(self) -> int:
        return int(self._group["height"].chunks[0])

    # ---------------------------------------------------------------- reading

    def array(self, name: str) -> zarr.Array:
        """The zarr array ``name``; its shape is the committed one (from the consolidated metadata)."""
        if name not in ARRAYS:
            raise KeyError(f"{name!r} is not an array of the schema")
        return self._group[name]

    def read(self, name: str, index: int | slice | np.ndarray | Sequence[int] = slice(None)) -> np.ndarray:
        """Samples of array ``name`` at ``index`` (an int, a slice or integer indices), as numpy.

        Raises:
            StoreError: a chunk it needs is missing or fails its checksum or decoding (one line naming
                the array, the chunk and its samples).
        """
        arr = self.array(name)
        chunks = self._chunks_of(index, arr.chunks[0])
        if self.schema_version in KNOWN_SCHEMA_VERSIONS:  # older writers left all-fill chunks unwritten
            check_chunks(self.path, name, arr, chunks, self.n, exists=self._exists)
        try:
            return self._read(arr, index)
        except (IndexError, KeyError):
            raise
        except Exception as err:  # zarr and numcodecs raise many kinds for a damaged chunk
            raise StoreError(locate_read_error(self.path, name, arr, chunks, self.n, err)) from err

    def _chunks_of(self, index, chunk: int) -> np.ndarray:
        """Chunk indices (along the sample axis) that a read of ``index`` touches."""
        if isinstance(index, slice):
            start, stop, step = index.indices(self.n)
            rows = np.arange(start, stop, step)
            if step == 1 and stop > start:
                return np.arange(start // chunk, (stop - 1) // chunk + 1)
        elif np.isscalar(index):
            rows = np.asarray([int(index) % self.n]) if -self.n <= int(index) < self.n else np.zeros(0, int)
        else:
            rows = np.asarray(index, dtype=np.int64)
            rows = rows[(rows >= 0) & (rows < self.n)]
        return np.unique(rows // chunk)

    def _read(self, arr: zarr.Array, index) -> np.ndarray:
        if isinstance(index, slice):
            start, stop, step = index.indices(self.n)
            if step == 1:
                return np.asarray(arr[start:stop])
            return np.asarray(arr[start:stop])[::step]
        if np.isscalar(index):
            i = int(index)  # type: ignore[arg-type]
            if not -self.n <= i < self.n:
                raise IndexError(f"{self.path}: sample {i} out of range (n = {self.n})")
            return np.asarray(arr[i % self.n])
        idx = np.asarray(index, dtype=np.int64)
        if idx.size and (idx.min() < 0 or idx.max() >= self.n):
            raise IndexError(f"{self.path}: sample indices out of range [0, {self.n})")
        if idx.size == 0:
            return np.zeros((0, *arr.shape[1:]), dtype=arr.dtype)
        # Read each needed chunk once: sort, fetch orthogonally, then restore the requested order.
        order = np.argsort(idx, kind="stable")
        uniq, inverse = np.unique(idx[order], return_inverse=True)
        values = np.asarray(arr.oindex[uniq])
        out = np.empty((idx.size, *arr.shape[1:]), dtype=arr.dtype)
        out[order] = values[inverse]
        return out

    def load_all(self, names: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """Every committed sample of ``names`` (default: all arrays) as numpy."""
        return {name: self.read(name) for name in (names or ARRAYS)}

    def split_indices(self, split: int | str) -> np.ndarray:
        """Sample indices of a split (``0|1|2`` or ``"train"|"val"|"test"``), ascending."""
        code = split_code(split)
        if "split" not in self._cache:
            self._cache["split"] = self.read("split")
        return np.flatnonzero(self._cache["split"] == code)

    def episodes_table(self) -> dict[str, np.ndarray]:
        """Per-episode table: ``id``, ``first_sample``, ``n_samples``, ``split`` and the context columns."""
        table = self._group[EPISODE_GROUP]
        names = list(EPISODE_COLUMNS) + list(self.attrs.get("context_fields", {}))
        out = {}
        for name in names:
            col = table[name]
            try:
                out[name] = np.asarray(col[: self.n_episodes])
            except Exception as err:  # a damaged chunk of the table: name it
                m, key = self.n_episodes, f"{EPISODE_GROUP}/{name}"
                chunks = range(-(-m // col.chunks[0]))
                raise StoreError(locate_read_error(self.path, key, col, chunks, m, err)) from err
        return out

    def split_summary(self) -> dict[str, dict[str, int]]:
        """Samples and groups per split name."""
        t = self.episodes_table()
        return {
            name: {
                "samples": int(t["n_samples"][t["split"] == code].sum()),
                "groups": int(np.unique(t["id"][t["split"] == code]).size),
            }
            for code, name in enumerate(SPLIT_NAMES)
        }
