"""The zarr v3 sample store: :class:`StoreWriter` appends episodes, :class:`SampleStore` reads them.

Layout of a store directory (a zarr v3 group on the local file system)::

    zarr.json             group attributes (below) + consolidated metadata of every array
    height/ normals/ ...  the arrays of :data:`wam.schemas.sample.ARRAYS`, sample axis 0, with
                          ``dimension_names``; one chunk length along the sample axis for all
    episodes/             per-episode table: id, first_sample, n_samples, split, context columns
    .wam-writer.lock      flock of the (single) writer

Group attributes: ``schema_version``, ``domain``, ``resolution_m``, ``roi_size_m``, ``roi_cells``,
``bucket_capacity_m3`` (None when unknown), ``tau_h_m``, ``chunk_samples``, ``split`` (seed, fractions,
method), ``norm`` (see :mod:`wam.schemas.stats`), ``norm_accumulator`` (its mergeable state),
``provenance`` (generator, version, config, seed, source files), ``context_fields`` and ``committed``
(``n_samples``, ``n_episodes``, ``last_episode``).

Crash safety. Every file is written atomically (:class:`~wam.schemas.atomic_store.AtomicLocalStore`).
A commit (of one episode, or of a batch of them: ``commit_every``) writes the episodes' samples and
table rows, and only then rewrites the root ``zarr.json`` in one atomic replace carrying the new
``committed`` marker, the updated norm and the consolidated metadata (so ``xarray.open_zarr`` and any
zarr reader also see exactly the committed samples). Readers and the validator look at
``[0:committed]`` only, so a half-written episode is never visible; a resumed writer truncates the
arrays back to the marker (resetting the tail of the last partial chunk, so the chunks match those of
an uninterrupted run byte for byte). A store being created is built in a hidden sibling directory
and renamed into place, so it either does not exist or is a valid empty store.

Append cost. An append costs the same at any store size: the writer keeps the committed rows of each
array's last, partial chunk in memory and writes that chunk whole (no read and decode of the old
chunk), arrays grow a chunk at a time (each array's own ``zarr.json``, whose shape may run ahead of
the marker, is rewritten once per chunk and trimmed at :meth:`StoreWriter.close`), and the root
``zarr.json`` is dumped by the C JSON encoder. What is left per commit is re-encoding the partial
chunks and ~20 small file writes; ``commit_every`` spreads that over several episodes.

Concurrency. zarr is only safe when writers touch distinct chunks; appends share the last chunk, so
one writer holds an exclusive lock and a second one fails with :class:`~wam.errors.StoreError`.
Parallel generation sends finished episodes to that one writer, which appends them in episode-id
order, so the bytes do not depend on the number of workers.

Example::

    with StoreWriter(path, domain="minslope", roi_cells=50, bucket_capacity_m3=6.0, tau_h_m=0.02,
                     provenance={"generator": "wam.datagen.minslope", "seed": 0}) as w:
        for eid in range(100):
            if eid not in w.committed_episodes:
                w.append_episode(eid, simulate(eid), context={"geometry_id": "cone-3"})
    s = SampleStore.open(path)
    x = s.read("height", slice(0, 64)); train = s.split_indices("train")
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import time
import uuid
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import zarr
from zarr.codecs import BloscCodec

from wam.errors import InputError, StoreError
from wam.schemas.atomic_store import AtomicLocalStore, WriterLock, atomic_write_bytes, remove_stale_temp_files
from wam.schemas.invariants import check_samples
from wam.schemas.sample import ARRAYS, SCHEMA_VERSION, SPLIT_NAMES, array_shape
from wam.schemas.splits import assign_group_splits, check_fractions, split_code, split_of_group
from wam.schemas.stats import NORM_INPUTS, NormAccumulator, compute_norm

__all__ = [
    "EPISODE_COLUMNS",
    "EPISODE_GROUP",
    "KNOWN_SCHEMA_VERSIONS",
    "EpisodeReorderBuffer",
    "SampleStore",
    "StoreWriter",
    "resplit",
    "sample_chunk_length",
]

KNOWN_SCHEMA_VERSIONS = ("1.0",)
EPISODE_GROUP = "episodes"
EPISODE_COLUMNS: dict[str, str] = {
    "id": "int32",
    "first_sample": "int64",
    "n_samples": "int32",
    "split": "uint8",
}
EPISODE_CHUNK = 1024
TARGET_CHUNK_BYTES = 1 << 20
_INT32 = np.iinfo(np.int32)


def sample_chunk_length(roi_cells: int, *, target_bytes: int = TARGET_CHUNK_BYTES) -> int:
    """Samples per chunk: the power of two that makes a ``height`` chunk at least ``target_bytes``.

    R = 25 -> 512, R = 50 -> 128, R = 300 -> 4 (1.3, 1.3 and 1.4 MB of float32 heights; ``normals``
    chunks are three times larger).
    """
    per_sample = 4 * int(roi_cells) ** 2
    return max(1, 2 ** math.ceil(math.log2(max(1.0, target_bytes / per_sample))))


def _fill_value(dtype: np.dtype):
    if dtype.kind == "f":
        return np.nan
    if dtype.kind in "OUT":
        return ""
    return -1 if dtype.kind == "i" else 0


def _compressor(dtype: np.dtype) -> BloscCodec:
    # Byte-shuffle groups the exponent bytes of floats; bit-shuffle packs 0/1 masks eight to a byte.
    # zstd level 1: on MinSlope ROI-10 samples it compresses 5x faster than level 5 (0.21 vs 1.09 ms
    # of CPU per sample) for a 6 % larger store (ratio 2.20 vs 2.34): the write is on the
    # generators' critical path, the disk is not.
    shuffle = "bitshuffle" if dtype.itemsize == 1 else "shuffle"
    return BloscCodec(cname="zstd", clevel=1, shuffle=shuffle)


def _jsonable(obj: Any) -> Any:
    """JSON round trip (numpy scalars to Python); raises TypeError for what JSON cannot hold."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))


def _flatten_context(context: Mapping, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in context.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten_context(value, prefix=f"{name}."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(_jsonable(list(value)))
        else:
            out[name] = value.item() if isinstance(value, np.generic) else value
    return out


def _context_kind(value: Any) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int64"
    if isinstance(value, float):
        return "float64"
    if isinstance(value, str):
        return "str"
    return None


def _write_root(root: Path, attrs: Mapping, members: Mapping[str, dict], *, durable: bool) -> None:
    """Write the root ``zarr.json``: attributes and consolidated metadata, in one atomic replace.

    ``members`` maps each member's path (``height``, ``episodes/id`` ...) to its metadata document (the
    array's own ``zarr.json`` contents, with the committed shape). The document is dumped with the C
    JSON encoder (no indent): zarr's own serialisation goes through ``dataclasses.asdict`` and the
    pure-Python indenting encoder, ~30 ms per commit at R = 50, paid on every append.
    """
    doc = {
        "attributes": dict(attrs),
        "zarr_format": 3,
        "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": dict(members)},
        "node_type": "group",
    }
    data = json.dumps(doc, allow_nan=True).encode()
    atomic_write_bytes(Path(root) / "zarr.json", data, durable=durable)


def _member_doc(arr: zarr.Array, *, rows: int | None = None) -> dict:
    """An array's metadata document for the consolidated metadata, with ``rows`` along axis 0."""
    doc = arr.metadata.to_dict()
    if rows is not None:
        doc["shape"] = [int(rows), *doc["shape"][1:]]
    return doc


_EMPTY_GROUP_DOC = {
    "attributes": {"description": "one row per committed episode"},
    "zarr_format": 3,
    "consolidated_metadata": {"kind": "inline", "must_understand": False, "metadata": {}},
    "node_type": "group",
}


def _open_group(path: Path, *, mode: str, durable: bool = False, consolidated: bool = False) -> zarr.Group:
    store = AtomicLocalStore(path, read_only=(mode == "r"), durable=durable)
    try:
        return zarr.open_group(store=store, mode=mode, use_consolidated=consolidated or False)
    except Exception as err:  # zarr raises many kinds (FileNotFoundError, JSONDecodeError, KeyError...)
        raise StoreError(f"{path}: cannot open the zarr group ({type(err).__name__}: {err})") from err


class StoreWriter:
    """Create or resume a sample store and append episodes to it (single writer, crash safe).

    Args:
        path: Store directory (created when missing).
        domain: Domain name (``"minslope"``, ``"mpm"``, ``"field"`` ...).
        roi_cells: R, cells per ROI side (25, 50 or 300).
        resolution_m: Cell size [m]; always 0.2 in wam.
        roi_size_m: ROI side length [m]; default ``roi_cells * resolution_m``.
        bucket_capacity_m3: Heaped bucket capacity C [m^3], or None when unknown (then s_V = p99 volume).
        tau_h_m: The domain's changed-region threshold tau_H [m].
        provenance: Generator, version, config, seed, source files (JSON-serialisable).
        split_seed: Seed of the per-episode split hash (used when ``append_episode`` gets no split).
        split_fractions: Train, val, test fractions of the hash split.
        chunk_samples: Samples per chunk; default :func:`sample_chunk_length` (~1 MB height chunks).
        durable: fsync every file (power-loss safety; not needed against a killed process).
        commit_every: Commit once this many appended episodes are waiting (1: every append is
            committed before it returns). Larger values buffer small episodes (a field event is one
            sample) in memory and commit them together, which rewrites the shared last chunk of every
            array and the root ``zarr.json`` once per batch instead of once per episode.
        commit_interval_s: Also commit when the oldest waiting episode has waited this long [s]
            (checked at each append); None: no time limit.

    With ``commit_every > 1`` an episode becomes visible at the commit that includes it (at the latest
    at :meth:`flush` or :meth:`close`); a writer killed before then loses only the waiting episodes,
    never the store's validity, and a resumed run writes them again (the bytes do not depend on the
    batching).

    Resuming an existing store checks that ``domain``, ``roi_cells``, ``resolution_m``, ``roi_size_m``,
    ``bucket_capacity_m3`` and ``tau_h_m`` agree with it, and that ``provenance``'s ``generator``,
    ``config`` and ``seed`` (where both give them) are unchanged.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        domain: str,
        roi_cells: int,
        resolution_m: float = 0.2,
        roi_size_m: float | None = None,
        bucket_capacity_m3: float | None,
        tau_h_m: float,
        provenance: Mapping[str, Any],
        split_seed: int = 0,
        split_fractions: Sequence[float] = (0.6, 0.2, 0.2),
        chunk_samples: int | None = None,
        durable: bool = False,
        commit_every: int = 1,
        commit_interval_s: float | None = None,
    ) -> None:
        roi_cells = int(roi_cells)
        if roi_cells <= 0:
            raise InputError(f"{path}: roi_cells must be positive, got {roi_cells}")
        if not (resolution_m > 0 and tau_h_m >= 0):
            raise InputError(f"{path}: resolution_m must be > 0 and tau_h_m >= 0")
        if bucket_capacity_m3 is not None and not bucket_capacity_m3 > 0:
            raise InputError(f"{path}: bucket_capacity_m3 must be positive or None, got {bucket_capacity_m3}")
        try:
            fractions = check_fractions(split_fractions)
        except ValueError as err:
            raise InputError(f"{path}: {err}") from None
        try:
            provenance = _jsonable(dict(provenance))
        except (TypeError, ValueError) as err:
            raise InputError(f"{path}: provenance is not JSON-serialisable ({err})") from None
        params = {
            "schema_version": SCHEMA_VERSION,
            "domain": str(domain),
            "resolution_m": float(resolution_m),
            "roi_size_m": float(roi_size_m if roi_size_m is not None else roi_cells * resolution_m),
            "roi_cells": roi_cells,
            "bucket_capacity_m3": None if bucket_capacity_m3 is None else float(bucket_capacity_m3),
            "tau_h_m": float(tau_h_m),
            "chunk_samples": int(chunk_samples) if chunk_samples else sample_chunk_length(roi_cells),
            "split": {"seed": int(split_seed), "fractions": list(fractions), "method": "hash"},
            "provenance": provenance,
        }
        self._setup(
            Path(path),
            params=params,
            durable=durable,
            commit_every=commit_every,
            commit_interval_s=commit_interval_s,
        )

    @classmethod
    def resume(
        cls,
        path: str | os.PathLike,
        *,
        durable: bool = False,
        commit_every: int = 1,
        commit_interval_s: float | None = None,
    ) -> StoreWriter:
        """Reopen an existing store for appending with its stored parameters."""
        self = cls.__new__(cls)
        self._setup(
            Path(path),
            params=None,
            durable=durable,
            commit_every=commit_every,
            commit_interval_s=commit_interval_s,
        )
        return self

    # ------------------------------------------------------------------ setup

    def _setup(
        self,
        path: Path,
        *,
        params: dict | None,
        durable: bool,
        commit_every: int,
        commit_interval_s: float | None,
    ) -> None:
        if int(commit_every) < 1:
            raise InputError(f"{path}: commit_every must be >= 1, got {commit_every}")
        if commit_interval_s is not None and not commit_interval_s >= 0:
            raise InputError(f"{path}: commit_interval_s must be >= 0 or None, got {commit_interval_s}")
        self.path = path
        self.durable = durable
        self.commit_every = int(commit_every)
        self.commit_interval_s = commit_interval_s
        # Validated episodes waiting for the next commit, and when the oldest arrived (monotonic s).
        self._pending: list[tuple[int, dict, int, dict]] = []
        self._pending_since = 0.0
        if params is not None and not _store_exists(path):
            _create_store(path, params, durable=durable)
        if not _store_exists(path):
            raise StoreError(f"{path}: no sample store here")
        self._lock = WriterLock(path)
        self._lock.acquire()
        try:
            self._open_existing(params)
        except BaseException:
            self._lock.release()
            raise

    def _open_existing(self, params: dict | None) -> None:
        path = self.path
        group = _open_group(path, mode="r+", durable=self.durable)
        attrs = dict(group.attrs)
        if "committed" not in attrs:
            raise StoreError(f"{path}: not a wam sample store (no 'committed' attribute)")
        if attrs.get("schema_version") not in KNOWN_SCHEMA_VERSIONS:
            raise StoreError(f"{path}: unknown schema_version {attrs.get('schema_version')!r}")
        if params is not None:
            for key in (
                "domain",
                "roi_cells",
                "resolution_m",
                "roi_size_m",
                "bucket_capacity_m3",
                "tau_h_m",
                "chunk_samples",
            ):
                if attrs.get(key) != params[key]:
                    raise StoreError(
                        f"{path}: cannot resume: {key} is {attrs.get(key)!r} in the store, "
                        f"{params[key]!r} requested"
                    )
            old, new = attrs.get("provenance") or {}, params["provenance"]
            for key in ("generator", "config", "seed"):
                if key in old and key in new and old[key] != new[key]:
                    raise StoreError(
                        f"{path}: cannot resume: provenance {key} differs from the store's "
                        f"({old[key]!r} vs {new[key]!r})"
                    )
        self._group = group
        self._attrs = attrs
        try:
            self._arrays = {name: group[name] for name in ARRAYS}
            table = group[EPISODE_GROUP]
            self._table_group = table
            self._table = {name: table[name] for name in EPISODE_COLUMNS}
            self._context = {name: table[name] for name in attrs.get("context_fields", {})}
        except KeyError as err:
            raise StoreError(f"{path}: array {err} is missing; the store is damaged") from None
        for name, arr in self._arrays.items():
            if arr.dtype != ARRAYS[name].dtype:
                raise StoreError(
                    f"{path}: array {name!r} has dtype {arr.dtype}, schema says {ARRAYS[name].dtype}"
                )
        committed = attrs["committed"]
        self._n = int(committed["n_samples"])
        self._n_episodes = int(committed["n_episodes"])
        self._acc = NormAccumulator.from_dict(attrs["norm_accumulator"])
        remove_stale_temp_files(path)
        self._truncate()
        ids = self._table["id"][: self._n_episodes] if self._n_episodes else np.zeros(0, np.int32)
        self._episode_ids: set[int] = set(np.asarray(ids).tolist())
        self._fields: dict[str, str] = dict(attrs.get("context_fields", {}))
        # The committed rows of every array's last, partial chunk, kept in memory: an append then
        # writes whole chunks (from the chunk's start), which zarr encodes without first reading and
        # decoding the chunk it replaces.
        self._tails: dict[str, np.ndarray] = {}
        for key, arr, n in self._all_arrays():
            start = (n // arr.chunks[0]) * arr.chunks[0]
            self._tails[key] = np.asarray(arr[start:n]) if n > start else _empty_rows(arr)
        self._docs: dict[str, dict] = {}  # metadata documents of the members, shape left as stored

    def _all_arrays(self):
        """(consolidated key, array, committed rows) of every array of the store."""
        for name, arr in self._arrays.items():
            yield name, arr, self._n
        for name, arr in {**self._table, **self._context}.items():
            yield f"{EPISODE_GROUP}/{name}", arr, self._n_episodes

    def _truncate(self) -> None:
        """Cut every array back to the committed marker (drops a half-written episode)."""
        for arrays, n in (
            (self._arrays, self._n),
            (self._table, self._n_episodes),
            (self._context, self._n_episodes),
        ):
            for name, arr in arrays.items():
                _truncate_array(arr, n, where=f"{self.path}: {name}")
        if self._n_episodes == 0:
            # Context columns of a killed first episode were never committed: the next first episode
            # defines them afresh. (Removed directly: zarr's group deletion would rewrite parents.)
            for entry in (self.path / EPISODE_GROUP).iterdir():
                if entry.is_dir() and entry.name not in EPISODE_COLUMNS:
                    shutil.rmtree(entry)

    # ------------------------------------------------------------------ properties

    @property
    def n_samples(self) -> int:
        """Committed samples."""
        return self._n

    @property
    def n_episodes(self) -> int:
        return self._n_episodes

    @property
    def committed_episodes(self) -> set[int]:
        """Ids of the committed episodes (a resumed generator skips them)."""
        return set(self._episode_ids)

    @property
    def pending_episodes(self) -> list[int]:
        """Ids of the appended episodes waiting for the next commit (``commit_every > 1``), in order."""
        return [eid for eid, _, _, _ in self._pending]

    @property
    def attrs(self) -> dict:
        return dict(self._attrs)

    @property
    def roi_cells(self) -> int:
        return int(self._attrs["roi_cells"])

    # ------------------------------------------------------------------ appending

    def append_episode(
        self,
        episode_id: int,
        samples: Mapping[str, np.ndarray],
        *,
        context: Mapping[str, Any] | None = None,
        split: int | str | None = None,
    ) -> None:
        """Append one episode atomically: fully visible once committed, invisible before.

        With ``commit_every = 1`` (the default) it is committed before this returns; otherwise at the
        commit of its batch (see the class docstring).

        Args:
            episode_id: The grouping unit (int32); must not be committed yet.
            samples: Every array of the schema except ``split``, with a leading axis of the episode's
                samples; ``episode`` may be omitted (filled with ``episode_id``), ``step`` too (0..n-1).
                Values are cast to the schema dtypes (float64 to float32, bool to uint8).
            context: Per-episode context (pile geometry id, material parameters); nested dicts are
                flattened with ``.``; numbers, bools and strings; lists are stored as JSON strings.
                Every episode of a store must give the same fields.
            split: ``0|1|2`` or ``"train"|"val"|"test"`` from the generator (e.g. geometry-disjoint);
                default: a seeded hash of ``episode_id`` (``split_seed``, ``split_fractions``).

        Raises:
            InputError: a missing, extra, misshaped or mistyped array, or a broken invariant (names the
                episode and the array).
            StoreError: the episode is already committed.
        """
        self.append_episodes([episode_id], [samples], contexts=[context], splits=[split])

    def append_episodes(
        self,
        episode_ids: Sequence[int],
        samples: Sequence[Mapping[str, np.ndarray]],
        *,
        contexts: Sequence[Mapping[str, Any] | None] | None = None,
        splits: Sequence[int | str | None] | None = None,
    ) -> None:
        """Append several episodes in one commit (all visible or none): fewer rewrites of shared chunks.

        The store's bytes equal those of appending the same episodes one at a time. Arguments as in
        :meth:`append_episode`, one entry per episode; every episode is checked before anything is
        written. With ``commit_every > 1`` they join the waiting episodes and are committed with them.
        """
        m = len(episode_ids)
        contexts = list(contexts) if contexts is not None else [None] * m
        splits = list(splits) if splits is not None else [None] * m
        if not (len(samples) == len(contexts) == len(splits) == m) or m == 0:
            raise InputError(
                f"{self.path}: append_episodes needs as many samples, contexts and splits as ids"
            )
        prepared = []
        waiting = {eid for eid, _, _, _ in self._pending}
        seen = self._episode_ids | waiting
        fields = self._fields
        for eid, episode, context, split in zip(episode_ids, samples, contexts, splits, strict=True):
            eid = int(eid)
            where = f"{self.path}: episode {eid}"
            if not _INT32.min <= eid <= _INT32.max:
                raise InputError(f"{where}: episode id does not fit int32")
            if eid in seen:
                raise StoreError(
                    f"{where} is already committed"
                    if eid in self._episode_ids
                    else f"{where} is already waiting to be committed"
                    if eid in waiting
                    else f"{where} appears twice in one append"
                )
            seen.add(eid)
            data = _coerce_samples(episode, eid, roi_cells=self.roi_cells, where=where)
            violations = check_samples(data, bucket_capacity_m3=self._attrs["bucket_capacity_m3"])
            if violations:
                raise InputError(
                    f"{where}: " + "; ".join(str(v) for v in violations) + " (indices within the episode)"
                )
            if split is None:
                cfg = self._attrs["split"]
                code = split_of_group(eid, seed=cfg["seed"], fractions=cfg["fractions"])
            else:
                try:
                    code = split_code(split)
                except ValueError as err:
                    raise InputError(f"{where}: {err}") from None
            data["split"] = np.full(data["height"].shape[0], code, dtype=np.uint8)
            first = self._n_episodes + len(self._pending) + len(prepared) == 0
            row, fields = self._context_row(context, where, fields, first=first)
            prepared.append((eid, data, code, row))
        if not self._pending:
            self._pending_since = time.monotonic()
        self._pending.extend(prepared)
        self._fields = fields
        due = len(self._pending) >= self.commit_every or (
            self.commit_interval_s is not None
            and time.monotonic() - self._pending_since >= self.commit_interval_s
        )
        if due:
            self.flush()

    def flush(self) -> int:
        """Commit the waiting episodes now (in append order); returns their number."""
        if not self._pending:
            return 0
        prepared = self._pending
        m = len(prepared)
        fields = self._fields
        n0, e0 = self._n, self._n_episodes
        counts = [d["height"].shape[0] for _, d, _, _ in prepared]
        k = int(sum(counts))
        for name, arr in self._arrays.items():
            block = prepared[0][1][name] if m == 1 else np.concatenate([d[name] for _, d, _, _ in prepared])
            self._write_rows(name, arr, n0, block)
        table = {
            "id": [eid for eid, _, _, _ in prepared],
            "first_sample": (n0 + np.concatenate([[0], np.cumsum(counts)[:-1]])).tolist(),
            "n_samples": counts,
            "split": [code for _, _, code, _ in prepared],
        }
        for name, arr in self._table.items():
            self._write_rows(f"{EPISODE_GROUP}/{name}", arr, e0, np.asarray(table[name], dtype=arr.dtype))
        self._ensure_context_columns(fields)
        for name, arr in self._context.items():
            values = [row[name] for _, _, _, row in prepared]
            block = np.array(values, dtype=str if fields[name] == "str" else arr.dtype)
            self._write_rows(f"{EPISODE_GROUP}/{name}", arr, e0, block)

        acc = NormAccumulator.from_dict(self._acc.to_dict())
        for _, data, code, _ in prepared:  # one episode at a time: the same floats as single appends
            if code == 0:
                acc.add(**{name: data[name] for name in NORM_INPUTS})
        attrs = dict(self._attrs)
        attrs["norm_accumulator"] = acc.to_dict()
        attrs["norm"] = acc.norm(bucket_capacity_m3=attrs["bucket_capacity_m3"], tau_h_m=attrs["tau_h_m"])
        attrs["context_fields"] = dict(fields)
        attrs["committed"] = {"n_samples": n0 + k, "n_episodes": e0 + m, "last_episode": prepared[-1][0]}
        self._commit(attrs, n_samples=n0 + k, n_episodes=e0 + m)
        self._acc = acc
        self._n, self._n_episodes = n0 + k, e0 + m
        self._episode_ids.update(eid for eid, _, _, _ in prepared)
        self._pending = []
        return m

    def _write_rows(self, key: str, arr: zarr.Array, n0: int, block: np.ndarray) -> None:
        """Write ``block`` as rows ``[n0, n0 + len(block))`` of ``arr`` (uncommitted until the commit).

        The rows are written from the start of the chunk holding row ``n0``, prefixed by the cached
        committed rows of that chunk, so every chunk is written whole: no read and decode of the old
        chunk. The array grows a whole chunk at a time (its own ``zarr.json`` is rewritten once per
        chunk, not once per append); the consolidated metadata gives the committed rows, and
        :meth:`close` trims the arrays to them.
        """
        chunk = arr.chunks[0]
        end = n0 + len(block)
        if -(-end // chunk) * chunk > arr.shape[0]:
            arr.resize((-(-end // chunk) * chunk, *arr.shape[1:]))
        tail = self._tails[key]
        start = n0 - len(tail)
        keep = end - (end // chunk) * chunk  # committed rows of the new last, partial chunk
        parts = [tail, block]
        if keep:
            # Pad to the chunk's end with the fill value (what an exactly sized array's edge chunk holds):
            # zarr skips reading a chunk only when the selection covers all of it.
            parts.append(_fill_rows(arr, chunk - keep))
        region = np.concatenate([p for p in parts if len(p)])
        arr[start : start + len(region)] = region
        self._tails[key] = region[end - keep - start : end - start].copy() if keep else _empty_rows(arr)

    def _ensure_context_columns(self, fields: Mapping[str, str]) -> None:
        for name in [n for n in self._context if n not in fields]:  # left by a failed first append
            shutil.rmtree(self.path / EPISODE_GROUP / name, ignore_errors=True)
            del self._context[name]
            self._tails.pop(f"{EPISODE_GROUP}/{name}", None)
            self._docs.pop(f"{EPISODE_GROUP}/{name}", None)
        for name, kind in fields.items():
            if name in self._context:
                continue
            dtype = str if kind == "str" else kind
            # Created through a store rooted at episodes/: zarr's Group.create_array would also
            # rewrite the parent groups' zarr.json, clobbering the root's committed marker.
            self._context[name] = zarr.create_array(
                store=AtomicLocalStore(self.path / EPISODE_GROUP, durable=self.durable),
                name=name,
                overwrite=True,
                shape=(0,),
                chunks=(EPISODE_CHUNK,),
                dtype=dtype,
                dimension_names=("episode",),
                fill_value=_fill_value(np.dtype(dtype)),
                compressors=_compressor(np.dtype("float64")),
            )
            self._tails[f"{EPISODE_GROUP}/{name}"] = _empty_rows(self._context[name])
            self._docs.pop(f"{EPISODE_GROUP}/{name}", None)

    def _context_row(
        self, context: Mapping[str, Any] | None, where: str, fields: dict[str, str], *, first: bool
    ) -> tuple[dict, dict[str, str]]:
        """Flatten and check one episode's context; the store's first episode defines the fields."""
        flat = _flatten_context(context or {})
        for name in flat:
            if name in EPISODE_COLUMNS:
                raise InputError(f"{where}: context field {name!r} clashes with an episode-table column")
        if first:
            fields = {}
            for name, value in flat.items():
                kind = _context_kind(value)
                if kind is None:
                    raise InputError(
                        f"{where}: context field {name!r} has unsupported type {type(value).__name__}"
                    )
                fields[name] = kind
        if set(flat) != set(fields):
            missing, extra = sorted(set(fields) - set(flat)), sorted(set(flat) - set(fields))
            raise InputError(
                f"{where}: context fields differ from the store's (missing {missing}, extra {extra})"
            )
        for name, kind in fields.items():
            value = flat[name]
            ok = {
                "bool": isinstance(value, bool),
                "str": isinstance(value, str),
                "int64": isinstance(value, int) and not isinstance(value, bool),
                "float64": isinstance(value, int | float) and not isinstance(value, bool),
            }[kind]
            if not ok:
                raise InputError(f"{where}: context field {name!r} must be {kind}, got {value!r}")
        return flat, fields

    def _members(self, n_samples: int, n_episodes: int) -> dict[str, dict]:
        """Consolidated metadata documents of every member, with the committed rows as shape."""
        members: dict[str, dict] = {}
        for key, arr, _ in self._all_arrays():
            if key not in self._docs:
                self._docs[key] = _member_doc(arr)
            rows = n_episodes if key.startswith(f"{EPISODE_GROUP}/") else n_samples
            members[key] = {**self._docs[key], "shape": [rows, *self._docs[key]["shape"][1:]]}
        members[EPISODE_GROUP] = _EMPTY_GROUP_DOC
        return dict(sorted(members.items(), key=lambda kv: ("/" in kv[0], kv[0])))

    def _commit(self, attrs: dict, *, n_samples: int | None = None, n_episodes: int | None = None) -> None:
        n_samples = self._n if n_samples is None else n_samples
        n_episodes = self._n_episodes if n_episodes is None else n_episodes
        _write_root(self.path, attrs, self._members(n_samples, n_episodes), durable=self.durable)
        self._attrs = attrs

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        """Commit the waiting episodes, trim the arrays to the committed rows, release the writer lock."""
        try:
            self.flush()
            # Arrays grow a chunk at a time; trimmed, their own zarr.json gives the committed shape
            # too (for readers that skip the consolidated metadata), the same after any resume.
            for _, arr, n in self._all_arrays():
                if arr.shape[0] != n:
                    arr.resize((n, *arr.shape[1:]))
        finally:
            self._lock.release()

    def __enter__(self) -> StoreWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"StoreWriter({str(self.path)!r}, n_samples={self._n}, n_episodes={self._n_episodes})"


class EpisodeReorderBuffer:
    """Append episodes finished out of order (parallel workers) in a fixed order, so bytes never depend on
    the number of workers or their timing.

    Args:
        writer: The store's single writer.
        episode_ids: The order in which episodes must be appended (already committed ones are skipped).
        batch: Commit once at least this many episodes are ready in order (the last commit may be smaller).

    Example::

        buf = EpisodeReorderBuffer(writer, range(n_episodes), batch=8)
        for eid, samples, context in pool.imap_unordered(simulate, buf.pending):
            buf.push(eid, samples, context=context)
        buf.flush()
    """

    def __init__(self, writer: StoreWriter, episode_ids: Sequence[int], *, batch: int = 1) -> None:
        self.writer = writer
        done = writer.committed_episodes
        self._order = [int(e) for e in episode_ids if int(e) not in done]
        self._next = 0  # position in _order of the next episode to append
        self._held: dict[int, tuple] = {}
        self._ready: list[tuple] = []
        self.batch = max(1, int(batch))

    @property
    def pending(self) -> list[int]:
        """Episode ids still to be pushed or appended, in append order."""
        return [e for e in self._order[self._next :] if e not in self._held]

    def push(self, episode_id: int, samples: Mapping[str, np.ndarray], *, context=None, split=None) -> int:
        """Hand over a finished episode; returns how many episodes were committed by this call."""
        eid = int(episode_id)
        if eid not in self._order[self._next :] or eid in self._held:
            raise StoreError(
                f"{self.writer.path}: episode {eid} is not expected (already pushed or not listed)"
            )
        self._held[eid] = (samples, context, split)
        while self._next < len(self._order) and self._order[self._next] in self._held:
            e = self._order[self._next]
            self._ready.append((e, *self._held.pop(e)))
            self._next += 1
        if len(self._ready) >= self.batch or (self._next == len(self._order) and self._ready):
            return self.flush()
        return 0

    def flush(self) -> int:
        """Commit the episodes that are ready (in order); returns their number."""
        ready, self._ready = self._ready, []
        if ready:
            self.writer.append_episodes(
                [r[0] for r in ready],
                [r[1] for r in ready],
                contexts=[r[2] for r in ready],
                splits=[r[3] for r in ready],
            )
        return len(ready)


def _store_exists(path: Path) -> bool:
    return (path / "zarr.json").is_file()


def _remove_dead_creations(path: Path) -> None:
    """Delete the hidden build directories of creators of ``path`` that were killed."""
    for entry in path.parent.glob(f".{path.name}.creating-*"):
        try:
            pid = int(entry.name.rsplit("-", 2)[-2])
            os.kill(pid, 0)  # raises if no such process
        except ProcessLookupError:
            shutil.rmtree(entry, ignore_errors=True)
        except (ValueError, PermissionError):
            continue


def _create_store(path: Path, params: dict, *, durable: bool) -> None:
    """Build an empty store in a hidden sibling directory and rename it into place."""
    path.parent.mkdir(parents=True, exist_ok=True)
    _remove_dead_creations(path)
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
                fill_value=_fill_value(spec.dtype),
                compressors=_compressor(spec.dtype),
                attributes={"units": spec.units, "description": spec.description},
            )
            members[name] = _member_doc(arr)
        table = group.create_group(EPISODE_GROUP, attributes={"description": "one row per committed episode"})
        members[EPISODE_GROUP] = _EMPTY_GROUP_DOC
        for name, dtype in EPISODE_COLUMNS.items():
            arr = table.create_array(
                name,
                shape=(0,),
                chunks=(EPISODE_CHUNK,),
                dtype=dtype,
                dimension_names=("episode",),
                fill_value=_fill_value(np.dtype(dtype)),
                compressors=_compressor(np.dtype(dtype)),
            )
            members[f"{EPISODE_GROUP}/{name}"] = _member_doc(arr)
        acc = NormAccumulator()
        attrs = {
            **params,
            "norm": acc.norm(bucket_capacity_m3=params["bucket_capacity_m3"], tau_h_m=params["tau_h_m"]),
            "norm_accumulator": acc.to_dict(),
            "context_fields": {},
            "committed": {"n_samples": 0, "n_episodes": 0, "last_episode": None},
        }
        members = dict(sorted(members.items(), key=lambda kv: ("/" in kv[0], kv[0])))
        _write_root(tmp, attrs, members, durable=durable)
        if path.is_dir() and not any(path.iterdir()):
            path.rmdir()
        try:
            os.rename(tmp, path)
        except OSError:
            if not _store_exists(path):  # another writer won the race otherwise: open theirs
                raise StoreError(
                    f"{path}: cannot create the store (path exists and is not a store)"
                ) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _row_dtype(arr: zarr.Array):
    return arr.dtype if arr.dtype.kind != "T" else str


def _fill_rows(arr: zarr.Array, n: int) -> np.ndarray:
    """``n`` rows of ``arr`` holding its fill value."""
    return np.full((int(n), *arr.shape[1:]), arr.fill_value, dtype=_row_dtype(arr))


def _empty_rows(arr: zarr.Array) -> np.ndarray:
    return _fill_rows(arr, 0)


def _truncate_array(arr: zarr.Array, n: int, *, where: str) -> None:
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


def _coerce_samples(samples: Mapping[str, np.ndarray], eid: int, *, roi_cells: int, where: str) -> dict:
    if "split" in samples:
        raise InputError(f"{where}: pass the split as append_episode(split=...), not as a sample array")
    unknown = sorted(set(samples) - set(ARRAYS))
    if unknown:
        raise InputError(f"{where}: unknown arrays {unknown}; the schema has {sorted(ARRAYS)}")
    if "height" not in samples:
        raise InputError(f"{where}: array 'height' is missing")
    k = int(np.shape(samples["height"])[0]) if np.ndim(samples["height"]) else 0
    if k <= 0:
        raise InputError(f"{where}: an episode needs at least one sample")
    out: dict[str, np.ndarray] = {}
    for name, spec in ARRAYS.items():
        if name == "split":
            continue
        if name not in samples:
            if name == "episode":
                out[name] = np.full(k, eid, dtype=np.int32)
                continue
            if name == "step":
                out[name] = np.arange(k, dtype=np.int32)
                continue
            raise InputError(f"{where}: array {name!r} is missing")
        a = np.asarray(samples[name])
        shape = array_shape(spec, k, roi_cells)
        if a.shape != shape:
            raise InputError(f"{where}: array {name!r} has shape {a.shape}, expected {shape} {spec.dims}")
        if spec.dtype.kind == "f":
            if a.dtype.kind not in "fiub":
                raise InputError(f"{where}: array {name!r} has dtype {a.dtype}, expected {spec.dtype}")
        elif a.dtype.kind not in "iub":
            raise InputError(f"{where}: array {name!r} has dtype {a.dtype}, expected {spec.dtype} (integers)")
        elif a.size:
            info = np.iinfo(spec.dtype)
            lo, hi = int(a.min()), int(a.max())
            if lo < info.min or hi > info.max:
                raise InputError(f"{where}: array {name!r} has values [{lo}, {hi}] outside {spec.dtype}")
        out[name] = np.ascontiguousarray(a, dtype=spec.dtype)
    if (out["episode"] != eid).any():
        raise InputError(f"{where}: array 'episode' holds ids other than {eid}")
    return out


class SampleStore:
    """Read-only view of the committed samples of a store (use :meth:`open`).

    Attributes:
        path: Store directory.
        n: Committed samples (every read is limited to ``[0:n]``).
        attrs: Group attributes (see the module docstring).
    """

    def __init__(self, path: Path, group: zarr.Group, attrs: dict) -> None:
        self.path = path
        self._group = group
        self.attrs = attrs
        committed = attrs["committed"]
        self.n = int(committed["n_samples"])
        self.n_episodes = int(committed["n_episodes"])
        self._cache: dict[str, np.ndarray] = {}

    @classmethod
    def open(cls, path: str | os.PathLike) -> SampleStore:
        """Open a store; raises :class:`StoreError` naming the path when it is missing or damaged."""
        path = Path(path)
        if not path.is_dir():
            raise StoreError(f"{path}: no such store directory")
        if not (path / "zarr.json").is_file():
            raise StoreError(f"{path}: zarr.json is missing; not a zarr store")
        group = _open_group(path, mode="r", consolidated=True)
        attrs = dict(group.attrs)
        for key in ("schema_version", "domain", "roi_cells", "committed", "norm"):
            if key not in attrs:
                raise StoreError(f"{path}: not a wam sample store (attribute {key!r} missing)")
        if attrs["schema_version"] not in KNOWN_SCHEMA_VERSIONS:
            raise StoreError(f"{path}: unknown schema_version {attrs['schema_version']!r}")
        self = cls(path, group, attrs)
        for name in ARRAYS:
            try:
                arr = group[name]
            except KeyError:
                raise StoreError(f"{path}: array {name!r} is missing") from None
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
        """Samples of array ``name`` at ``index`` (an int, a slice or integer indices), as numpy."""
        arr = self.array(name)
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
        return {name: np.asarray(table[name][: self.n_episodes]) for name in names}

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


def resplit(
    path: str | os.PathLike, *, seed: int, fractions: Sequence[float] = (0.6, 0.2, 0.2), durable: bool = False
) -> dict[int, int]:
    """Draw a new group-disjoint split of an existing store and recompute its norm from the new train split.

    Holds the writer lock. The ``split`` array is rewritten in place, so a resplit killed midway leaves
    the attribute ``resplit_in_progress`` set (the validator reports it); running it again completes it.

    Returns:
        ``{episode_id: split_code}``.
    """
    try:
        fractions = check_fractions(fractions)
    except ValueError as err:
        raise InputError(f"{path}: {err}") from None
    w = StoreWriter.resume(path, durable=durable)
    try:
        attrs = dict(w._attrs)
        attrs["resplit_in_progress"] = True
        w._commit(attrs)
        ids = np.asarray(w._table["id"][: w.n_episodes])
        first = np.asarray(w._table["first_sample"][: w.n_episodes])
        counts = np.asarray(w._table["n_samples"][: w.n_episodes])
        assignment = assign_group_splits(ids.tolist(), seed=seed, fractions=fractions)
        codes = np.array([assignment[int(e)] for e in ids], dtype=np.uint8)
        split = np.zeros(w.n_samples, dtype=np.uint8)
        for f, c, code in zip(first.tolist(), counts.tolist(), codes.tolist(), strict=True):
            split[f : f + c] = code
        if w.n_samples:
            w._arrays["split"][: w.n_samples] = split
        if w.n_episodes:
            w._table["split"][: w.n_episodes] = codes

        def read_block(name, a, b):
            return w._arrays[name][a:b]

        norm, acc = compute_norm(
            read_block,
            w.n_samples,
            split == 0,
            bucket_capacity_m3=attrs["bucket_capacity_m3"],
            tau_h_m=attrs["tau_h_m"],
            block=w._arrays["height"].chunks[0],
        )
        attrs = dict(w._attrs)
        attrs.pop("resplit_in_progress", None)
        attrs["split"] = {"seed": int(seed), "fractions": list(fractions), "method": "assign_group_splits"}
        attrs["norm"], attrs["norm_accumulator"] = norm, acc.to_dict()
        w._commit(attrs)
        w._acc = acc
        return {int(e): int(c) for e, c in zip(ids.tolist(), codes.tolist(), strict=True)}
    finally:
        with contextlib.suppress(Exception):
            w.close()
