"""Check every invariant of a sample store: :func:`validate_store` returns the violations found.

One ``_check_*`` per section, in order; each adds what it learns to a :class:`_Store` for the next:

- root: the root ``zarr.json`` parses and is a zarr v3 group;
- attributes: present, ``schema_version`` current (an older one names ``wam migrate``), ``domain`` a
  name, ``committed`` a count, no interrupted resplit;
- arrays: every array of the schema has its own readable ``zarr.json`` with the schema's dtype,
  dimension names, shape for R, chunk shape and checksummed codecs; the consolidated metadata (what
  readers such as xarray use) agrees with it and gives the committed count; one chunk length; the
  ``x``/``y`` coordinates give the ROI cell centres; no unknown arrays;
- chunks: every committed chunk file exists (a deleted one would read back as fill values);
- episode table: consistent with the committed marker;
- values (the committed samples ``[0:n]``, block by block, so memory stays bounded): every chunk
  passes its checksum and decodes, the per-sample invariants of :mod:`wam.schemas.invariants`,
  ``split`` in {0, 1, 2} and group-disjoint, the samples agree with the episode table, each stored
  ``digest`` equals the sample's content, and no content appears in two splits;
- norm: the stored ``norm`` and accumulator (``stats.json``) equal those computed from the train split, with
  positive std and ``s_V`` from the store's ``bucket_capacity_m3``.

Each violation names its kind (:data:`KINDS`), the first few sample indices and the total count.
:func:`check_store` runs the cheap sections (everything but the values) before training or
evaluation; :func:`repair_store` fixes what can be re-derived.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zarr

from wam.errors import StoreError
from wam.progress import progress_bar
from wam.schemas.digest import sample_digests
from wam.schemas.invariants import MAX_LISTED, SAMPLE_KINDS, Violation, check_samples, merge_violations
from wam.schemas.sample import ARRAYS, COORDINATES, array_shape
from wam.schemas.stats import NORM_INPUTS, NormAccumulator, norm_close
from wam.schemas.store.attributes import STATS_FILE, decode_attrs, load_accumulator
from wam.schemas.store.integrity import committed_problem, locate_read_error
from wam.schemas.store.layout import (
    EPISODE_COLUMNS,
    EPISODE_GROUP,
    KNOWN_SCHEMA_VERSIONS,
    MIGRATABLE_SCHEMA_VERSIONS,
    chunk_count,
    chunk_file,
    coordinate_values,
    schema_version_problem,
)
from wam.schemas.store.remote import is_url, local_copy

__all__ = ["KINDS", "REQUIRED_ATTRS", "Violation", "check_store", "validate_store"]

REQUIRED_ATTRS = (
    "schema_version",
    "domain",
    "resolution_m",
    "roi_size_m",
    "roi_cells",
    "roi_x_min_m",
    "roi_y_min_m",
    "bucket_capacity_m3",
    "tau_h_m",
    "norm",
    "provenance",
    "committed",
)

# Every kind of violation the validator reports, with what it means (docs/store.md lists them all).
KINDS: dict[str, str] = {
    "store_missing": "the store path is not a directory",
    "zarr_json_invalid": "the root zarr.json is missing, unreadable or not a zarr v3 group",
    "attrs_missing": "required group attributes are missing",
    "schema_version_old": "the store has an older schema version (run `wam migrate`)",
    "schema_version_unknown": "the schema version is not one this wam knows",
    "domain_invalid": "the domain attribute is not a lower-case name, or not the one a command needs",
    "committed_invalid": "the committed marker is not a count",
    "resplit_interrupted": "a resplit was interrupted (run it again)",
    "array_missing": "an array of the schema is missing",
    "array_metadata_invalid": "an array's own zarr.json is missing or unreadable",
    "array_wrong_shape": "an array's shape does not fit the schema for R",
    "array_wrong_dtype": "an array's dtype is not the schema's",
    "array_wrong_dims": "an array's dimension names are not the schema's",
    "array_wrong_chunks": "an array's chunk shape is not one sample-axis block of whole samples",
    "array_no_checksum": "an array's codecs carry no crc32c checksum",
    "consolidated_stale": "the consolidated metadata does not give the committed count",
    "consolidated_mismatch": "the consolidated metadata disagrees with the array's own (dtype, chunks, ...)",
    "chunks_inconsistent": "arrays use different chunk lengths along the sample axis",
    "unknown_array": "an array that is not in the schema",
    "coordinate_invalid": "an x/y coordinate array is missing or does not give the ROI cell centres",
    "chunk_missing": "a committed chunk file is missing (it would read as fill values)",
    "chunk_corrupt": "a chunk fails its checksum or cannot be decoded",
    "committed_inconsistent": "the committed marker disagrees with the arrays or the episode table",
    "episodes_table_invalid": "the episode table disagrees with itself or the samples",
    "split_invalid": "a split code other than 0, 1, 2",
    "split_leakage": "samples of one episode lie in different splits",
    "duplicate_across_splits": "the same sample content (digest) lies in two splits",
    "digest_mismatch": "a sample's content differs from its stored digest",
    **SAMPLE_KINDS,
    "norm_stale": "the stored norm differs from the one computed from the train split",
    "norm_accumulator_stale": "the norm accumulator (stats.json) is missing or differs from the train split",
    "norm_invalid": "the norm has a non-positive std or an s_V other than the bucket capacity",
}
_BLOCK_BYTES = 64 << 20  # bytes of all arrays read at once
_DOMAIN = re.compile(r"^[a-z][a-z0-9_-]*$")


@dataclass
class _Store:
    """What the checks have learned about a store so far."""

    path: Path
    root: dict = field(default_factory=dict)
    attrs: dict = field(default_factory=dict)
    n: int = 0
    n_episodes: int = 0
    roi_cells: int = 0
    healthy: dict[str, zarr.Array] = field(default_factory=dict)
    chunk_lengths: dict[str, int] = field(default_factory=dict)
    table: dict[str, np.ndarray] = field(default_factory=dict)
    expected_episode: np.ndarray | None = None
    expected_split: np.ndarray | None = None
    train_acc: NormAccumulator | None = None
    stop: bool = False  # a later section cannot run

    @property
    def capacity(self):
        return self.attrs.get("bucket_capacity_m3")


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        return json.loads(path.read_text()), None
    except FileNotFoundError:
        return None, "missing"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"unreadable ({type(err).__name__}: {err})"


def _listed(indices: np.ndarray) -> tuple[list[int], int]:
    return np.asarray(indices[:MAX_LISTED]).astype(int).tolist(), int(np.size(indices))


def _open(path: Path, name: str) -> zarr.Array:
    return zarr.open_array(store=zarr.storage.LocalStore(path, read_only=True), path=name, mode="r")


def _check_root(s: _Store) -> list[Violation]:
    if not s.path.is_dir():
        s.stop = True
        return [Violation("store_missing", "not a directory")]
    root, err = _read_json(s.path / "zarr.json")
    if root is None or root.get("zarr_format") != 3 or root.get("node_type") != "group":
        s.stop = True
        what = err if root is None else "not a zarr v3 group"
        return [Violation("zarr_json_invalid", f"zarr.json is {what}")]
    raw = root.get("attributes") or {}
    s.root, s.attrs = root, decode_attrs(raw)
    acc = load_accumulator(s.path, raw)
    if acc is not None:
        s.attrs["norm_accumulator"] = acc
    return []


def _check_attrs(s: _Store, *, domain: str | None = None) -> list[Violation]:
    out: list[Violation] = []
    attrs = s.attrs
    version = attrs.get("schema_version")
    if "schema_version" in attrs and version not in KNOWN_SCHEMA_VERSIONS:
        # An older store has another set of attributes: name only the version and what to run.
        kind = "schema_version_old" if version in MIGRATABLE_SCHEMA_VERSIONS else "schema_version_unknown"
        s.stop = True
        return [Violation(kind, schema_version_problem(version))]
    missing = [k for k in REQUIRED_ATTRS if k not in attrs]
    if missing:
        out.append(Violation("attrs_missing", f"group attributes missing: {missing}"))
        if "committed" in missing or "roi_cells" in missing:
            s.stop = True
            return out
    name = attrs.get("domain")
    if "domain" in attrs and not (isinstance(name, str) and _DOMAIN.match(name)):
        out.append(Violation("domain_invalid", f"domain {name!r} is not a lower-case name"))
    elif domain is not None and name != domain:
        out.append(Violation("domain_invalid", f"domain is {name!r}; this needs a {domain!r} store"))
    if attrs.get("resplit_in_progress"):
        out.append(Violation("resplit_interrupted", "a resplit was interrupted; run it again to complete it"))
    problem = committed_problem(attrs["committed"])
    roi_cells = attrs["roi_cells"]
    if problem is None and not (isinstance(roi_cells, int) and roi_cells > 0):
        problem = f"roi_cells is {roi_cells!r}, not a positive integer"
    if problem:
        s.stop = True
        return [*out, Violation("committed_invalid", problem)]
    s.n = attrs["committed"]["n_samples"]
    s.n_episodes = attrs["committed"]["n_episodes"]
    s.roi_cells = roi_cells
    return out


def _has_checksum(codecs) -> bool:
    return any(isinstance(c, dict) and c.get("name") == "crc32c" for c in codecs or ())


def _chunk_shape(meta: dict) -> tuple[int, ...]:
    return tuple(((meta.get("chunk_grid") or {}).get("configuration") or {}).get("chunk_shape") or ())


def _check_arrays(s: _Store) -> list[Violation]:
    """Each array's own metadata against the schema, and the consolidated copy against both."""
    out: list[Violation] = []
    path, n = s.path, s.n
    consolidated = ((s.root.get("consolidated_metadata") or {}).get("metadata")) or {}
    for name, spec in ARRAYS.items():
        meta, err = _read_json(path / name / "zarr.json")
        if meta is None:
            kind = (
                "array_missing"
                if err == "missing" and not (path / name).exists()
                else "array_metadata_invalid"
            )
            out.append(Violation(kind, f"array {name!r}: {name}/zarr.json is {err}"))
            continue
        problems = []
        shape = tuple(meta.get("shape") or ())
        expected = array_shape(spec, n, s.roi_cells)
        if len(shape) != len(expected) or shape[1:] != expected[1:]:
            dims = ", ".join(map(str, expected[1:]))
            problems.append(
                ("array_wrong_shape", f"shape {shape}, schema {spec.dims} needs (>= {n}, {dims})")
            )
        elif shape[0] < n:
            problems.append(("committed_inconsistent", f"{shape[0]} samples, {n} committed"))
        try:
            arr = _open(path, name)
        except Exception as exc:  # a zarr.json zarr cannot parse
            out.append(Violation("array_metadata_invalid", f"array {name!r} cannot be opened ({exc})"))
            continue
        if arr.dtype != spec.dtype:
            problems.append(("array_wrong_dtype", f"dtype {arr.dtype}, schema needs {spec.dtype}"))
        if tuple(meta.get("dimension_names") or ()) != spec.dims:
            problems.append(
                (
                    "array_wrong_dims",
                    f"dimension_names {meta.get('dimension_names')}, schema needs {list(spec.dims)}",
                )
            )
        chunks = _chunk_shape(meta)
        if len(chunks) != len(expected) or chunks[1:] != expected[1:] or not chunks[0] >= 1:
            problems.append(("array_wrong_chunks", f"chunk shape {chunks}, needs (k, {expected[1:]})"))
        if not _has_checksum(meta.get("codecs")):
            problems.append(
                ("array_no_checksum", "codecs carry no crc32c checksum (chunk damage would pass)")
            )
        cons = consolidated.get(name)
        if cons is None or tuple(cons.get("shape") or ())[:1] != (n,):
            problems.append(
                (
                    "consolidated_stale",
                    f"consolidated metadata does not give the committed {n} samples "
                    "(readers such as xarray would see another count)",
                )
            )
        else:
            differ = sorted(k for k in set(meta) | set(cons) if k != "shape" and meta.get(k) != cons.get(k))
            if differ:
                problems.append(
                    (
                        "consolidated_mismatch",
                        f"consolidated metadata differs from the array's own in {differ}",
                    )
                )
        for kind, msg in problems:
            out.append(Violation(kind, f"array {name!r}: {msg}"))
        if chunks and chunks[0] >= 1:
            s.chunk_lengths[name] = int(chunks[0])
        if not any(kind not in ("consolidated_stale", "consolidated_mismatch") for kind, _ in problems):
            s.healthy[name] = arr
    if len(set(s.chunk_lengths.values())) > 1:
        out.append(Violation("chunks_inconsistent", f"sample-axis chunk lengths differ: {s.chunk_lengths}"))
    out += _check_coordinates(s, consolidated)
    for entry in sorted(os.listdir(path)):
        known = entry in ARRAYS or entry in COORDINATES or entry == EPISODE_GROUP
        if (path / entry / "zarr.json").is_file() and not known:
            out.append(Violation("unknown_array", f"{entry!r} is not an array of the schema"))
    return out


def _check_coordinates(s: _Store, consolidated: dict) -> list[Violation]:
    """``x`` and ``y`` exist, in the consolidated metadata too, and give the cell centres of the ROI."""
    try:
        want = coordinate_values(s.attrs)
    except (KeyError, TypeError, ValueError):
        return []  # the attributes are reported as missing or invalid
    out = []
    for name, spec in COORDINATES.items():
        try:
            arr = _open(s.path, name)
        except Exception as exc:  # missing or unreadable metadata: zarr raises many kinds
            problem = f"coordinate {name!r} cannot be opened ({type(exc).__name__})"
            out.append(Violation("coordinate_invalid", problem))
            continue
        try:
            values = arr[:]
        except Exception as exc:  # a chunk failing its checksum or decoding
            problem = f"array {name!r}: chunk 0 cannot be read: {type(exc).__name__}: {exc}"
            out.append(Violation("chunk_corrupt", problem))
            continue
        if values.shape != want[name].shape or not np.allclose(values, want[name], rtol=0, atol=1e-9):
            out.append(
                Violation(
                    "coordinate_invalid",
                    f"coordinate {name!r} does not give the {len(want[name])} cell centres from "
                    f"roi_{name}_min_m = {s.attrs.get(f'roi_{name}_min_m')} m",
                )
            )
        elif (consolidated.get(name) or {}).get("dimension_names") != list(spec.dims):
            problem = f"coordinate {name!r} is not in the consolidated metadata"
            out.append(Violation("coordinate_invalid", problem))
    return out


def _check_chunks(s: _Store) -> list[Violation]:
    """Every committed chunk of every array and episode column exists as a file."""
    out: list[Violation] = []
    columns = [*EPISODE_COLUMNS, *(s.attrs.get("context_fields") or {})]
    items = [(name, arr, s.n) for name, arr in s.healthy.items()]
    for col in columns:
        key = f"{EPISODE_GROUP}/{col}"
        try:
            items.append((key, _open(s.path, key), s.n_episodes))
        except Exception:  # reported by _check_episode_table
            continue
    for name, arr, rows in items:
        chunk = arr.chunks[0]
        missing = [
            ci
            for ci in range(chunk_count(rows, chunk))
            if not chunk_file(s.path, name, ci, arr.ndim).is_file()
        ]
        if missing:
            first = missing[0] * chunk
            out.append(
                Violation(
                    "chunk_missing",
                    f"array {name!r}: {len(missing)} committed chunk(s) missing, first chunk {missing[0]} "
                    f"(from sample {first}); they would read as fill values",
                    [int(m) * chunk for m in missing[:MAX_LISTED]] if name in ARRAYS else [],
                    len(missing),
                )
            )
            s.healthy.pop(name, None)
    return out


def _check_episode_table(s: _Store) -> list[Violation]:
    out: list[Violation] = []
    n, n_episodes = s.n, s.n_episodes
    for name in (*EPISODE_COLUMNS, *(s.attrs.get("context_fields") or {})):
        try:
            col = _open(s.path, f"{EPISODE_GROUP}/{name}")
        except Exception as exc:
            out.append(
                Violation("episodes_table_invalid", f"episode column {name!r} cannot be opened ({exc})")
            )
            continue
        if col.shape[0] < n_episodes:
            out.append(
                Violation(
                    "episodes_table_invalid",
                    f"episode column {name!r} has {col.shape[0]} rows, {n_episodes} committed",
                )
            )
            continue
        try:  # context columns too: every committed chunk is read once
            values = np.asarray(col[:n_episodes])
            if name in EPISODE_COLUMNS:
                s.table[name] = values
        except Exception as exc:
            chunks = range(chunk_count(n_episodes, col.chunks[0]))
            msg = locate_read_error(s.path, f"{EPISODE_GROUP}/{name}", col, chunks, n_episodes, exc)
            out.append(Violation("chunk_corrupt", msg.removeprefix(f"{s.path}: ")))
    if len(s.table) != len(EPISODE_COLUMNS):
        return out
    ids, first, counts = (
        s.table["id"],
        s.table["first_sample"].astype(np.int64),
        s.table["n_samples"].astype(np.int64),
    )
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]]) if n_episodes else np.zeros(0, np.int64)
    if np.unique(ids).size != ids.size:
        out.append(Violation("episodes_table_invalid", "episode ids repeat in the table"))
    if counts.sum() != n or not np.array_equal(first, starts) or (counts <= 0).any():
        out.append(
            Violation(
                "episodes_table_invalid",
                f"table rows do not tile the {n} committed samples (first_sample/n_samples)",
            )
        )
    elif not np.isin(s.table["split"], (0, 1, 2)).all():
        out.append(Violation("episodes_table_invalid", "table split codes outside {0, 1, 2}"))
    else:
        s.expected_episode = np.repeat(ids, counts)
        s.expected_split = np.repeat(s.table["split"], counts)
    last = s.attrs["committed"].get("last_episode")
    if n_episodes and last is not None and int(last) != int(ids[-1]):
        out.append(
            Violation("committed_inconsistent", f"committed last_episode {last} but table ends at {ids[-1]}")
        )
    return out


def _read_block(s: _Store, start: int, stop: int) -> tuple[dict[str, np.ndarray], list[Violation]]:
    """The block's rows of every healthy array; a chunk that fails its checksum is named and its array
    left out of this block's checks."""
    data, found = {}, []
    for name, arr in s.healthy.items():
        try:
            data[name] = np.asarray(arr[start:stop])
        except Exception as exc:  # the crc32c codec raises ValueError, blosc RuntimeError, ...
            chunk = arr.chunks[0]
            chunks = range(start // chunk, chunk_count(stop, chunk))
            msg = locate_read_error(s.path, name, arr, chunks, s.n, exc).removeprefix(f"{s.path}: ")
            ci = int(re.search(r"chunk (\d+)", msg).group(1)) if "chunk " in msg else start // chunk
            found.append(Violation("chunk_corrupt", msg, [ci * chunk], 1))
    return data, found


def _check_values(s: _Store, *, progress: bool | None) -> list[Violation]:
    n = s.n
    bytes_per_sample = sum(
        int(np.prod(array_shape(spec, 1, s.roi_cells))) * spec.dtype.itemsize for spec in ARRAYS.values()
    )
    chunk = max(s.chunk_lengths.values(), default=1)
    block = chunk * max(1, _BLOCK_BYTES // max(1, bytes_per_sample * chunk))
    group_split: dict[int, int] = {}
    digest_split: dict[int, tuple[int, int]] = {}  # digest -> (split, first sample)
    leak: list[int] = []
    duplicates: list[tuple[int, int]] = []
    acc = NormAccumulator()
    can_norm = all(k in s.healthy for k in (*NORM_INPUTS, "split"))
    found: list[Violation] = []
    blocks = progress_bar(
        range(0, n, block),
        desc=f"validate {s.path.name}",
        unit="block",
        leave=False,
        disable=None if progress is None else not progress,  # None: only on a terminal
    )
    for start in blocks:
        stop = min(start + block, n)
        data, bad_chunks = _read_block(s, start, stop)
        if bad_chunks:
            can_norm = False
            found += bad_chunks
        found += check_samples(data, bucket_capacity_m3=s.capacity, start=start)
        split, episode, digest = data.get("split"), data.get("episode"), data.get("digest")
        if split is not None:
            bad = np.flatnonzero(split > 2)
            if bad.size:
                found.append(Violation("split_invalid", "split must be 0, 1 or 2", *_listed(bad + start)))
        if split is not None and episode is not None:
            for e, sp, i in zip(episode.tolist(), split.tolist(), range(start, stop), strict=True):
                if group_split.setdefault(e, sp) != sp:
                    leak.append(i)
        for expected, got, what in (
            (s.expected_episode, episode, "episode ids"),
            (s.expected_split, split, "split"),
        ):
            if expected is not None and got is not None:
                bad = np.flatnonzero(got != expected[start:stop])
                if bad.size:
                    found.append(
                        Violation(
                            "episodes_table_invalid",
                            f"{what} differ from the episode table",
                            *_listed(bad + start),
                        )
                    )
        if digest is not None and all(k in data for k in ARRAYS):
            bad = np.flatnonzero(sample_digests(data) != digest)
            if bad.size:
                found.append(
                    Violation(
                        "digest_mismatch",
                        "sample content differs from its stored digest",
                        *_listed(bad + start),
                    )
                )
        if digest is not None and split is not None:
            for d, sp, i in zip(digest.tolist(), split.tolist(), range(start, stop), strict=True):
                seen = digest_split.setdefault(d, (sp, i))
                if seen[0] != sp:
                    duplicates.append((i, seen[1]))
        if can_norm:
            sel = data["split"] == 0
            if sel.any():
                acc.add(**{k: data[k][sel] for k in NORM_INPUTS})
    if leak:
        found.append(
            Violation(
                "split_leakage",
                "samples of one episode (group) lie in different splits",
                *_listed(np.asarray(leak)),
            )
        )
    if duplicates:
        i, j = duplicates[0]
        found.append(
            Violation(
                "duplicate_across_splits",
                f"the same scoop lies in two splits (leakage): sample {i} repeats sample {j}",
                *_listed(np.asarray([d[0] for d in duplicates])),
            )
        )
    s.train_acc = acc if can_norm else None
    return merge_violations(found)


def _norm_problems(s: _Store) -> list[Violation]:
    """What the stored norm itself shows: positive std, ``s_V`` from this store's capacity."""
    norm = s.attrs.get("norm")
    if not isinstance(norm, dict):
        return [Violation("norm_invalid", f"norm is {type(norm).__name__}, not a mapping")]
    problems = []
    for c, sd in enumerate(norm.get("std") or []):
        if sd is not None and not (isinstance(sd, int | float) and np.isfinite(sd) and sd > 0):
            problems.append(f"std[{c}] = {sd} is not positive")
    capacity = s.capacity
    if capacity is not None and (norm.get("s_V_source") != "capacity" or norm.get("s_V") != capacity):
        problems.append(
            f"s_V {norm.get('s_V')} ({norm.get('s_V_source')}) but bucket_capacity_m3 is {capacity}"
        )
    if capacity is None and norm.get("s_V_source") == "capacity":
        problems.append("s_V comes from a bucket capacity the store does not have")
    if problems:
        return [Violation("norm_invalid", "; ".join(problems), [], len(problems))]
    return []


def _stale(kind: str, what: str, problems: list[str]) -> Violation:
    more = f" (+{len(problems) - 2} more)" if len(problems) > 2 else ""
    return Violation(kind, f"{what}: " + "; ".join(problems[:2]) + more, [], len(problems))


def _no_accumulator() -> Violation:
    return Violation(
        "norm_accumulator_stale",
        f"{STATS_FILE} does not hold the norm accumulator the store names (missing, unreadable or "
        "changed; the next append would fail)",
    )


def _check_norm(s: _Store) -> list[Violation]:
    out = _norm_problems(s)
    if s.train_acc is None or not isinstance(s.attrs.get("norm"), dict):
        return out
    fresh = s.train_acc.norm(bucket_capacity_m3=s.capacity, tau_h_m=s.attrs.get("tau_h_m"))
    problems = norm_close(s.attrs["norm"], fresh)
    if problems:
        out.append(_stale("norm_stale", "stored norm differs from the train split", problems))
    if "norm_accumulator" not in s.attrs:
        out.append(_no_accumulator())
    else:
        try:
            from_acc = _accumulator_norm(s)
            acc_problems = norm_close(from_acc, fresh)
        except (KeyError, TypeError, ValueError) as exc:
            acc_problems = [f"unreadable ({exc})"]
        if acc_problems:
            out.append(
                _stale(
                    "norm_accumulator_stale",
                    "stored norm accumulator differs from the train split "
                    "(the next append would write a wrong norm)",
                    acc_problems,
                )
            )
    return out


def _accumulator_norm(s: _Store):
    """The norm the stored accumulator gives (raises KeyError, TypeError or ValueError when unreadable)."""
    return NormAccumulator.from_dict(s.attrs["norm_accumulator"]).norm(
        bucket_capacity_m3=s.capacity, tau_h_m=s.attrs.get("tau_h_m")
    )


def _check_norm_cheap(s: _Store) -> list[Violation]:
    """The norm against the accumulator and against the digests and splits of the committed samples
    (two small arrays), without reading the cell arrays."""
    out = _norm_problems(s)
    norm = s.attrs.get("norm")
    if out or not isinstance(norm, dict):
        return out
    if "norm_accumulator" not in s.attrs:
        return [_no_accumulator()]
    try:
        problems = norm_close(norm, _accumulator_norm(s))
    except (KeyError, TypeError, ValueError) as exc:
        problems = [f"accumulator unreadable ({exc})"]
    if problems:
        return [_stale("norm_stale", "stored norm differs from its accumulator", problems)]
    if "digest" in s.healthy and "split" in s.healthy:
        try:
            digest, split = np.asarray(s.healthy["digest"][: s.n]), np.asarray(s.healthy["split"][: s.n])
        except Exception as exc:
            return [
                Violation("chunk_corrupt", f"digest or split cannot be read ({type(exc).__name__}: {exc})")
            ]
        train = split == 0
        acc = NormAccumulator(n_samples=int(train.sum()))
        acc.digest_sum = int(digest[train].sum(dtype=np.uint64))
        fresh = {"n_train_samples": acc.n_samples, "train_digest": f"{acc.digest_sum:016x}"}
        differ = [
            f"{k}: stored {norm.get(k)!r}, from the train split {v!r}"
            for k, v in fresh.items()
            if norm.get(k) != v
        ]
        if differ:
            out.append(_stale("norm_stale", "stored norm is not that of this store's train split", differ))
    return out


def _check_sample_values(s: _Store) -> list[Violation]:
    """The value checks on the per-sample arrays only (volume, action, split, episode, digest ...: a few
    dozen bytes a sample), not the cell arrays: cheap enough before every training run."""
    cells = {k: v for k, v in s.healthy.items() if v.ndim > 2}
    s.healthy = {k: v for k, v in s.healthy.items() if v.ndim <= 2}
    try:
        return _check_values(s, progress=False)
    finally:
        s.healthy.update(cells)


def _run(s: _Store, sections) -> list[Violation]:
    out: list[Violation] = []
    for check in sections:
        out += check(s)
        if s.stop:
            break
    return out


def validate_store(path: str | os.PathLike, *, progress: bool | None = None) -> list[Violation]:
    """All violations of the store at ``path`` (empty when it is valid).

    Args:
        path: Store directory, or an fsspec URL (checked on a downloaded copy).
        progress: Show a progress bar over the sample blocks (default: only on a terminal).
    """
    if is_url(path):
        with local_copy(str(path)) as local:
            return validate_store(local, progress=progress)
    s = _Store(Path(path))
    return _run(
        s,
        (
            _check_root,
            _check_attrs,
            _check_arrays,
            _check_chunks,
            _check_episode_table,
            lambda s: _check_values(s, progress=progress),
            _check_norm,
        ),
    )


def check_store(store, *, for_training: bool = True, domain: str | None = None) -> None:
    """Refuse a store a consumer must not use: the cheap checks of :func:`validate_store`, in one line.

    Reads the metadata, the commit marker, the episode table, the chunk listing and the per-sample
    arrays (volume, action, split, episode, digest ...: a few dozen bytes a sample), not the cell
    arrays. Checked: every section of :func:`validate_store` except the cell values, plus what the
    arrays alone cannot show: the norm is that of this store's train split (the sum of its digests),
    with positive std and ``s_V`` from the store's ``bucket_capacity_m3``; no interrupted resplit; the
    ``domain`` a command needs.

    Args:
        store: A store directory, an fsspec URL (checked on a downloaded copy) or an open
            :class:`~wam.schemas.store.SampleStore`.
        for_training: Also require a train split (a norm to normalise with).
        domain: The domain the command needs, or None for any.

    Raises:
        StoreError: the first problem, naming the store, with ``wam validate`` for the full list.
    """
    where = getattr(store, "path", store)
    if is_url(where):
        with local_copy(str(where)) as local:
            _check(local, str(where), for_training=for_training, domain=domain)
    else:
        _check(Path(where), str(where), for_training=for_training, domain=domain)


def _check(path: Path, name: str, *, for_training: bool, domain: str | None) -> None:
    s = _Store(path)
    found = _run(
        s,
        (
            _check_root,
            lambda s: _check_attrs(s, domain=domain),
            _check_arrays,
            _check_chunks,
            _check_episode_table,
            _check_sample_values,
            _check_norm_cheap,
        ),
    )
    if for_training and not found and not (s.attrs.get("norm") or {}).get("n_train_samples"):
        found.append(Violation("norm_invalid", "the store has no train samples (no norm to train with)"))
    if found:
        v = found[0]
        more = f" (+{len(found) - 1} more; `wam validate` lists them)" if len(found) > 1 else ""
        raise StoreError(f"{name}: {v.kind}: {v.message}{more}")
