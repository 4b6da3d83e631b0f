"""The single, crash-safe writer of a sample store (see :mod:`wam.schemas.store` for the protocol)."""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import zarr

from wam.errors import InputError, StoreError
from wam.schemas.atomic_store import AtomicLocalStore, WriterLock, remove_stale_temp_files
from wam.schemas.sample import ARRAYS, COORDINATES, SCHEMA_VERSION
from wam.schemas.splits import check_fractions, split_code, split_of_group
from wam.schemas.stats import NormAccumulator, NormMoments
from wam.schemas.store.attributes import decode_attrs, load_accumulator, write_accumulator
from wam.schemas.store.coerce import context_kind, flatten_context, jsonable
from wam.schemas.store.integrity import locate_read_error
from wam.schemas.store.layout import (
    EMPTY_GROUP_DOC,
    EPISODE_CHUNK,
    EPISODE_COLUMNS,
    EPISODE_GROUP,
    chunk_codecs,
    create_store,
    default_fill_value,
    empty_rows,
    fill_rows,
    member_doc,
    open_group,
    roi_origin,
    sample_chunk_length,
    schema_version_problem,
    store_exists,
    truncate_array,
    write_root,
)
from wam.schemas.store.prepare import PreparedEpisode, prepare_episode

__all__ = ["StoreWriter"]

_INT32 = np.iinfo(np.int32)


def _differences(old: Any, new: Any, where: str) -> list[str]:
    """Where two JSON values differ, as ``path: store value, requested value`` (nested mappings walked),
    so a refused resume names the settings instead of printing both configs."""
    if not (isinstance(old, dict) and isinstance(new, dict)):
        return [f"{where}: {old!r} in the store, {new!r} requested"]
    out: list[str] = []
    for key in sorted(set(old) | set(new), key=str):
        a, b = old.get(key, "<absent>"), new.get(key, "<absent>")
        if a != b:
            out += _differences(a, b, f"{where}.{key}")
    return out


def _first_differences(old: Any, new: Any, where: str, *, most: int = 4) -> str:
    """The first ``most`` of :func:`_differences`, and how many more there are."""
    diffs = _differences(old, new, where)
    more = f"; and {len(diffs) - most} more" if len(diffs) > most else ""
    return "; ".join(diffs[:most]) + more


def _writable(arr: zarr.Array) -> zarr.Array:
    # Every committed chunk is written, even one holding only the fill value (zarr skips those by
    # default), so a deleted chunk is a missing file, never a silent block of fill values.
    return arr.with_config({"write_empty_chunks": True})

class _Waiting(NamedTuple):
    """An appended episode waiting for its commit."""

    eid: int
    data: dict  # the schema arrays with split and digest
    code: int  # split code
    row: dict  # flattened context
    moments: NormMoments  # of its samples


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
        roi_x_min_m: Lower x edge of the ROI grid in its frame [m] (the ``x`` coordinates start half a
            cell above it); default wam's ROI convention: -1 m for a local ROI, 0 for Global-60.
        roi_y_min_m: Lower y edge of the ROI grid [m]; default -L/2 for a local ROI, 0 for Global-60.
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
        roi_x_min_m: float | None = None,
        roi_y_min_m: float | None = None,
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
            provenance = jsonable(dict(provenance))
        except (TypeError, ValueError) as err:
            raise InputError(f"{path}: provenance is not JSON-serialisable ({err})") from None
        x_min, y_min = roi_origin(roi_cells, resolution_m)
        params = {
            "schema_version": SCHEMA_VERSION,
            "domain": str(domain),
            "resolution_m": float(resolution_m),
            "roi_size_m": float(roi_size_m if roi_size_m is not None else roi_cells * resolution_m),
            "roi_cells": roi_cells,
            "bucket_capacity_m3": None if bucket_capacity_m3 is None else float(bucket_capacity_m3),
            "tau_h_m": float(tau_h_m),
            "chunk_samples": int(chunk_samples) if chunk_samples else sample_chunk_length(roi_cells),
            "roi_x_min_m": float(x_min if roi_x_min_m is None else roi_x_min_m),
            "roi_y_min_m": float(y_min if roi_y_min_m is None else roi_y_min_m),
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
        self._pending: list[_Waiting] = []
        self._pending_since = 0.0
        if params is not None and not store_exists(path):
            create_store(path, params, durable=durable)
        if not store_exists(path):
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
        group = open_group(path, mode="r+", durable=self.durable)
        raw = dict(group.attrs)
        attrs = decode_attrs(raw)
        if "committed" not in attrs:
            raise StoreError(f"{path}: not a wam sample store (no 'committed' attribute)")
        problem = schema_version_problem(attrs.get("schema_version"))
        if problem:
            raise StoreError(f"{path}: {problem}")
        if params is not None:
            for key in (
                "domain",
                "roi_cells",
                "resolution_m",
                "roi_size_m",
                "bucket_capacity_m3",
                "tau_h_m",
                "chunk_samples",
                "roi_x_min_m",
                "roi_y_min_m",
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
                        f"({_first_differences(old[key], new[key], key)})"
                    )
        self._group = group
        self._attrs = attrs
        try:
            self._arrays = {name: _writable(group[name]) for name in ARRAYS}
            table = group[EPISODE_GROUP]
            self._table_group = table
            self._table = {name: _writable(table[name]) for name in EPISODE_COLUMNS}
            self._context = {name: _writable(table[name]) for name in attrs.get("context_fields", {})}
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
        acc = load_accumulator(path, raw)
        # None: stats.json lost or damaged; `wam validate --repair` recomputes it (through this writer),
        # an append refuses until then.
        self._acc = None if acc is None else NormAccumulator.from_dict(acc)
        if acc is not None:
            attrs["norm_accumulator"] = acc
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
            try:
                self._tails[key] = np.asarray(arr[start:n]) if n > start else empty_rows(arr)
            except Exception as err:  # a damaged committed chunk: name it, append nothing
                chunks = [start // arr.chunks[0]]
                raise StoreError(locate_read_error(self.path, key, arr, chunks, n, err)) from err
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
                truncate_array(arr, n, where=f"{self.path}: {name}")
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
        return [entry.eid for entry in self._pending]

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
        samples: Mapping[str, np.ndarray] | PreparedEpisode,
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
                Values are cast to the schema dtypes (float64 to float32, bool to uint8). Or the
                episode already cast and checked elsewhere
                (:func:`~wam.schemas.store.prepare.prepare_episode`, e.g. in a worker process).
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
        samples: Sequence[Mapping[str, np.ndarray] | PreparedEpisode],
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
        waiting = {entry.eid for entry in self._pending}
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
            capacity = self._attrs["bucket_capacity_m3"]
            if isinstance(episode, PreparedEpisode):
                episode.check_for(eid, roi_cells=self.roi_cells, bucket_capacity_m3=capacity, where=where)
            else:
                episode = prepare_episode(episode, eid, roi_cells=self.roi_cells,
                                          bucket_capacity_m3=capacity, where=where)
            if split is None:
                cfg = self._attrs["split"]
                code = split_of_group(eid, seed=cfg["seed"], fractions=cfg["fractions"])
            else:
                try:
                    code = split_code(split)
                except ValueError as err:
                    raise InputError(f"{where}: {err}") from None
            data = {**episode.data, "split": np.full(episode.n_samples, code, dtype=np.uint8)}
            first = self._n_episodes + len(self._pending) + len(prepared) == 0
            row, fields = self._context_row(context, where, fields, first=first)
            prepared.append(_Waiting(eid, data, code, row, episode.moments))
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
        if self._acc is None:
            raise StoreError(
                f"{self.path}: stats.json does not hold the norm accumulator the store names; "
                "run `wam validate STORE --repair`"
            )
        prepared = self._pending
        m = len(prepared)
        fields = self._fields
        n0, e0 = self._n, self._n_episodes
        counts = [entry.data["height"].shape[0] for entry in prepared]
        k = int(sum(counts))
        for name, arr in self._arrays.items():
            block = prepared[0].data[name] if m == 1 else np.concatenate([e.data[name] for e in prepared])
            self._write_rows(name, arr, n0, block)
        table = {
            "id": [entry.eid for entry in prepared],
            "first_sample": (n0 + np.concatenate([[0], np.cumsum(counts)[:-1]])).tolist(),
            "n_samples": counts,
            "split": [entry.code for entry in prepared],
        }
        for name, arr in self._table.items():
            self._write_rows(f"{EPISODE_GROUP}/{name}", arr, e0, np.asarray(table[name], dtype=arr.dtype))
        self._ensure_context_columns(fields)
        for name, arr in self._context.items():
            values = [entry.row[name] for entry in prepared]
            block = np.array(values, dtype=str if fields[name] == "str" else arr.dtype)
            self._write_rows(f"{EPISODE_GROUP}/{name}", arr, e0, block)

        acc = NormAccumulator.from_dict(self._acc.to_dict())
        for entry in prepared:  # one episode at a time: the same floats as single appends
            if entry.code == 0:
                acc.add_moments(entry.moments)
        attrs = dict(self._attrs)
        attrs["norm_accumulator"] = acc.to_dict()
        attrs["norm"] = acc.norm(bucket_capacity_m3=attrs["bucket_capacity_m3"], tau_h_m=attrs["tau_h_m"])
        attrs["context_fields"] = dict(fields)
        attrs["committed"] = {"n_samples": n0 + k, "n_episodes": e0 + m, "last_episode": prepared[-1].eid}
        self._commit(attrs, n_samples=n0 + k, n_episodes=e0 + m)
        self._acc = acc
        self._n, self._n_episodes = n0 + k, e0 + m
        self._episode_ids.update(entry.eid for entry in prepared)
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
            parts.append(fill_rows(arr, chunk - keep))
        region = np.concatenate([p for p in parts if len(p)])
        arr[start : start + len(region)] = region
        self._tails[key] = region[end - keep - start : end - start].copy() if keep else empty_rows(arr)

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
                fill_value=default_fill_value(np.dtype(dtype)),
                compressors=chunk_codecs(np.dtype("float64")),
                config={"write_empty_chunks": True},
            )
            self._tails[f"{EPISODE_GROUP}/{name}"] = empty_rows(self._context[name])
            self._docs.pop(f"{EPISODE_GROUP}/{name}", None)

    def _context_row(
        self, context: Mapping[str, Any] | None, where: str, fields: dict[str, str], *, first: bool
    ) -> tuple[dict, dict[str, str]]:
        """Flatten and check one episode's context; the store's first episode defines the fields."""
        flat = flatten_context(context or {})
        for name in flat:
            if name in EPISODE_COLUMNS:
                raise InputError(f"{where}: context field {name!r} clashes with an episode-table column")
        if first:
            fields = {}
            for name, value in flat.items():
                kind = context_kind(value)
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
                self._docs[key] = member_doc(arr)
            rows = n_episodes if key.startswith(f"{EPISODE_GROUP}/") else n_samples
            members[key] = {**self._docs[key], "shape": [rows, *self._docs[key]["shape"][1:]]}
        for key in COORDINATES:
            if key not in self._docs:
                try:
                    self._docs[key] = member_doc(self._group[key])
                except KeyError:  # reported by the validator (coordinate_invalid)
                    continue
            members[key] = self._docs[key]
        members[EPISODE_GROUP] = EMPTY_GROUP_DOC
        return dict(sorted(members.items(), key=lambda kv: ("/" in kv[0], kv[0])))

    def _commit(self, attrs: dict, *, n_samples: int | None = None, n_episodes: int | None = None) -> None:
        n_samples = self._n if n_samples is None else n_samples
        n_episodes = self._n_episodes if n_episodes is None else n_episodes
        self._attrs = write_root(self.path, attrs, self._members(n_samples, n_episodes), durable=self.durable)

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
            if "norm_accumulator" in self._attrs:  # drop the previous commit's accumulator
                write_accumulator(self.path, self._attrs["norm_accumulator"], None, durable=self.durable)
        finally:
            self._lock.release()

    def __enter__(self) -> StoreWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"StoreWriter({str(self.path)!r}, n_samples={self._n}, n_episodes={self._n_episodes})"
