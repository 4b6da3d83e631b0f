"""The on-disk layout of a sample store: chunking, codecs, the root document, creation and truncation."""

from __future__ import annotations

import json
import math
import os
import shutil
import uuid
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import zarr
from zarr.codecs import BloscCodec, Crc32cCodec

from wam.errors import StoreError
from wam.geometry.roi import RoiSpec, roi_spec
from wam.schemas.atomic_store import AtomicLocalStore, atomic_write_bytes
from wam.schemas.sample import ARRAYS, COORDINATES, SCHEMA_VERSION, array_shape
from wam.schemas.stats import NormAccumulator
from wam.schemas.store.attributes import DIGEST_KEY, encode_attrs, write_accumulator

__all__ = [
    "EMPTY_GROUP_DOC",
    "EPISODE_CHUNK",
    "EPISODE_COLUMNS",
    "EPISODE_GROUP",
    "KNOWN_SCHEMA_VERSIONS",
    "MIGRATABLE_SCHEMA_VERSIONS",
    "TARGET_CHUNK_BYTES",
    "chunk_codecs",
    "chunk_count",
    "chunk_file",
    "coordinate_values",
    "create_store",
    "default_fill_value",
    "empty_rows",
    "fill_rows",
    "member_doc",
    "open_group",
    "remove_dead_creations",
    "roi_origin",
    "row_dtype",
    "sample_chunk_length",
    "schema_version_problem",
    "store_exists",
    "truncate_array",
    "write_root",
]

KNOWN_SCHEMA_VERSIONS = (SCHEMA_VERSION,)
# Older versions ``wam migrate`` converts to the current one.
MIGRATABLE_SCHEMA_VERSIONS = ("1.0", "2.0")
EPISODE_GROUP = "episodes"
EPISODE_COLUMNS: dict[str, str] = {
    "id": "int32",
    "first_sample": "int64",
    "n_samples": "int32",
    "split": "uint8",
}
EPISODE_CHUNK = 1024
TARGET_CHUNK_BYTES = 1 << 20


def sample_chunk_length(roi_cells: int, *, target_bytes: int = TARGET_CHUNK_BYTES) -> int:
    """Samples per chunk: the power of two that makes a ``height`` chunk at least ``target_bytes``.

    R = 25 -> 512, R = 50 -> 128, R = 300 -> 4 (1.3, 1.3 and 1.4 MB of float32 heights; ``normals``
    chunks are three times larger).
    """
    per_sample = 4 * int(roi_cells) ** 2
    return max(1, 2 ** math.ceil(math.log2(max(1.0, target_bytes / per_sample))))


def default_fill_value(dtype: np.dtype):
    if dtype.kind == "f":
        return np.nan
    if dtype.kind in "OUT":
        return ""
    return -1 if dtype.kind == "i" else 0


def chunk_codecs(dtype: np.dtype) -> tuple[BloscCodec, Crc32cCodec]:
    """The bytes-to-bytes codecs of every chunk: blosc/zstd, then a crc32c checksum of the compressed bytes.

    The checksum makes any changed byte of a chunk a read error (zarr checks it on every decode), which
    the reader and the validator turn into a one-line :class:`~wam.errors.StoreError` naming the chunk.
    """
    # Byte-shuffle groups the exponent bytes of floats; bit-shuffle packs 0/1 masks eight to a byte.
    # zstd level 1: on MinSlope ROI-10 samples it compresses 5x faster than level 5 (0.21 vs 1.09 ms
    # of CPU per sample) for a 6 % larger store (ratio 2.20 vs 2.34): the write is on the
    # generators' critical path, the disk is not.
    shuffle = "bitshuffle" if dtype.itemsize == 1 else "shuffle"
    return BloscCodec(cname="zstd", clevel=1, shuffle=shuffle), Crc32cCodec()


def chunk_file(root: Path, name: str, index: int, ndim: int) -> Path:
    """The file of chunk ``index`` along the sample axis of array ``name`` (one chunk along other axes)."""
    return Path(root, name, "c", str(int(index)), *("0",) * (ndim - 1))


def chunk_count(n: int, chunk: int) -> int:
    """Chunks holding ``n`` rows (the last may be partial)."""
    return -(-int(n) // int(chunk))


def schema_version_problem(version) -> str | None:
    """Why a store of ``version`` cannot be used as is (None when it can), with what to run."""
    if version in KNOWN_SCHEMA_VERSIONS:
        return None
    if version in MIGRATABLE_SCHEMA_VERSIONS:
        return f"schema_version {version} is older than this wam's {SCHEMA_VERSION}: run `wam migrate STORE`"
    return f"unknown schema_version {version!r} (this wam reads {', '.join(KNOWN_SCHEMA_VERSIONS)})"


def roi_origin(roi_cells: int, resolution_m: float) -> tuple[float, float]:
    """Lower x and y edges [m] of the ROI grid in its frame, by the convention of ``wam.geometry.roi``."""
    spec = roi_spec(int(roi_cells))
    spec = RoiSpec(int(roi_cells), float(resolution_m), world_fixed=spec.world_fixed)
    return float(spec.x_min_m), float(spec.y_min_m)


def coordinate_values(attrs: Mapping) -> dict[str, np.ndarray]:
    """The ``x`` and ``y`` coordinate arrays (cell centres [m]) of a store with root ``attrs``."""
    r, res = int(attrs["roi_cells"]), float(attrs["resolution_m"])
    centres = (np.arange(r) + 0.5) * res
    return {"x": float(attrs["roi_x_min_m"]) + centres, "y": float(attrs["roi_y_min_m"]) + centres}


def write_root(root: Path, attrs: Mapping, members: Mapping[str, dict], *, durable: bool) -> dict:
    """Write the root ``zarr.json``: attributes and consolidated metadata, in one atomic replace.

    ``attrs`` are the nested attributes; they are stored flat (:func:`encode_attrs`), their
    ``norm_accumulator`` in ``stats.json``, written first. Returns ``attrs`` with the accumulator's
    digest, as the root now names it.

    ``members`` maps each member's path (``height``, ``episodes/id`` ...) to its metadata document (the
    array's own ``zarr.json`` contents, with the committed shape). The document is dumped with the C
    JSON encoder (no indent): zarr's own serialisation goes through ``dataclasses.asdict`` and the
    pure-Python indenting encoder, ~30 ms per commit at R = 50, paid on every append.
    """
    attrs = dict(attrs)
    if "norm_accumulator" in attrs:
        attrs[DIGEST_KEY] = write_accumulator(
            root, attrs["norm_accumulator"], attrs.get(DIGEST_KEY), durable=durable
        )
    doc = {
        "attributes": encode_attrs(attrs),
        "zarr_format": 3,
        "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": dict(members)},
        "node_type": "group",
    }
    data = json.dumps(doc, allow_nan=True).encode()
    atomic_write_bytes(Path(root) / "zarr.json", data, durable=durable)
    return attrs


def member_doc(arr: zarr.Array, *, rows: int | None = None) -> dict:
    """An array's metadata document for the consolidated metadata, with ``rows`` along axis 0."""
    doc = arr.metadata.to_dict()
    if rows is not None:
        doc["shape"] = [int(rows), *doc["shape"][1:]]
    return doc


EMPTY_GROUP_DOC = {
    "attributes": {"description": "one row per committed episode"},
    "zarr_format": 3,
    "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": {}},
    "node_type": "group",
}


def open_group(path: Path, *, mode: str, durable: bool = False, consolidated: bool = False) -> zarr.Group:
    store = AtomicLocalStore(path, read_only=(mode == "r"), durable=durable)
    try:
        return zarr.open_group(store=store, mode=mode, use_consolidated=consolidated or False)
    except Exception as err:  # zarr raises many kinds (FileNotFoundError, JSONDecodeError, KeyError...)
        raise StoreError(f"{path}: cannot open the zarr group ({type(err).__name__}: {err})") from err

def store_exists(path: Path) -> bool:
    return (path / "zarr.json").is_file()


def remove_dead_creations(path: Path) -> None:
    """Delete the hidden build directories of creators of ``path`` that were killed."""
    for entry in path.parent.glob(f".{path.name}.creating-*"):
        try:
            pid = int(entry.name.rsplit("-", 2)[-2])
            os.kill(pid, 0)  # raises if no such process
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


def create_store(path: Path, params: dict, *, durable: bool) -> None:
    """Build an empty store in a hidden sibling directory and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_dead_creations(path)
    tmp = path.parent / f".{path.name}.creating-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        group = zarr.open_group(store=AtomicLocalStore(tmp, durable=durable), mode="w")
        roi_cells, chunk = params["roi_cells"], params["chunk_samples"]
        members: dict[str, dict] = {}
        for name, spec in ARRAYS.items():
            shape = array_shape(spec, 0, roi_cells)
            arr = group.create_array(
                name,
                shape=shape,
                chunks=(chunk, *shape[1:]),
                dtype=spec.dtype,
                dimension_names=spec.dims,
                fill_value=default_fill_value(spec.dtype),
                compressors=chunk_codecs(spec.dtype),
                attributes=spec.attributes(),
            )
            members[name] = member_doc(arr)
        for name, values in coordinate_values(params).items():
            spec = COORDINATES[name]
            arr = group.create_array(
                name,
                shape=values.shape,
                chunks=values.shape,
                dtype=spec.dtype,
                dimension_names=spec.dims,
                fill_value=default_fill_value(spec.dtype),
                compressors=chunk_codecs(spec.dtype),
                attributes={**spec.attributes(), "axis": name.upper()},
            )
            arr[:] = values
            members[name] = member_doc(arr)
        table = group.create_group(EPISODE_GROUP, attributes={"description": "one row per committed episode"})
        members[EPISODE_GROUP] = EMPTY_GROUP_DOC
        for name, dtype in EPISODE_COLUMNS.items():
            arr = table.create_array(
                name,
                shape=(0,),
                chunks=(EPISODE_CHUNK,),
                dtype=dtype,
                dimension_names=("episode",),
                fill_value=default_fill_value(np.dtype(dtype)),
                compressors=chunk_codecs(np.dtype(dtype)),
            )
            members[f"{EPISODE_GROUP}/{name}"] = member_doc(arr)
        acc = NormAccumulator()
        attrs = {
            **params,
            "norm": acc.norm(bucket_capacity_m3=params["bucket_capacity_m3"], tau_h_m=params["tau_h_m"]),
            "norm_accumulator": acc.to_dict(),
            "context_fields": {},
            "committed": {"n_samples": 0, "n_episodes": 0, "last_episode": None},
        }
        members = dict(sorted(members.items(), key=lambda kv: ("/" in kv[0], kv[0])))
        write_root(tmp, attrs, members, durable=durable)
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        try:
            os.rename(tmp, path)
        except OSError:
            if not store_exists(path):  # another writer won the race otherwise: open theirs
                raise StoreError(
                    f"{path}: cannot create the store (path exists and is not a store)"
                ) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def row_dtype(arr: zarr.Array):
    return arr.dtype if arr.dtype.kind != "T" else str


def fill_rows(arr: zarr.Array, n: int) -> np.ndarray:
    """``n`` rows of ``arr`` holding its fill value."""
    return np.full((int(n), *arr.shape[1:]), arr.fill_value, dtype=row_dtype(arr))


def empty_rows(arr: zarr.Array) -> np.ndarray:
    return fill_rows(arr, 0)


def truncate_array(arr: zarr.Array, n: int, *, where: str) -> None:
    size = arr.shape[0]
    if size < n:
        raise StoreError(f"{where} has {size} rows but {n} are committed; the store is damaged")
    if size == n:
        return
    chunk = arr.chunks[0]
    end = min(size, -(-n // chunk) * chunk)
    if end > n:
        # Reset the uncommitted rows of the last partial chunk to the fill value, so its bytes equal
        # those an uninterrupted run writes.
        fill = np.full(
            (end - n, *arr.shape[1:]), arr.fill_value, dtype=arr.dtype if arr.dtype.kind != "T" else str
        )
        arr[n:end] = fill
    arr.resize((n, *arr.shape[1:]))
