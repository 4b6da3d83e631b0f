"""Check every invariant of a sample store: :func:`validate_store` returns the violations found.

Structure: the root ``zarr.json`` parses; the attributes (``schema_version`` known, ``domain``,
``resolution_m``, ``roi_size_m``, ``roi_cells``, ``bucket_capacity_m3``, ``tau_h_m``, ``norm``,
``norm_accumulator``, ``provenance``, ``committed``) are present; every array of the schema exists with
its own readable ``zarr.json``, its dtype, its dimension names, its shape for R and at least the
committed number of samples; one chunk length along the sample axis; the consolidated metadata agrees
with the committed count; no unknown arrays; no interrupted resplit.

Values (only the committed samples ``[0:n]``, read block by block so memory stays bounded whatever the
store's size): the per-sample invariants of :mod:`wam.schemas.invariants`, ``split`` in {0, 1, 2},
every sample of an ``episode`` in one split (group-disjoint), the episode table consistent with the
samples (ids, first sample, counts, splits, the committed marker), and the stored ``norm`` equal to the
one computed from the train split.

Each violation names its kind and the first few sample indices (with the total count).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import zarr
from tqdm.auto import tqdm

from wam.schemas.invariants import MAX_LISTED, Violation, check_samples, merge_violations
from wam.schemas.sample import ARRAYS, array_shape
from wam.schemas.stats import NORM_INPUTS, NormAccumulator, norm_close
from wam.schemas.store import EPISODE_COLUMNS, EPISODE_GROUP, KNOWN_SCHEMA_VERSIONS

__all__ = ["REQUIRED_ATTRS", "Violation", "validate_store"]

REQUIRED_ATTRS = (
    "schema_version",
    "domain",
    "resolution_m",
    "roi_size_m",
    "roi_cells",
    "bucket_capacity_m3",
    "tau_h_m",
    "norm",
    "norm_accumulator",
    "provenance",
    "committed",
)
_BLOCK_BYTES = 64 << 20  # bytes of all arrays read at once


def _read_json(path: Path) -> tuple[dict | None, str | None]:
    try:
        return json.loads(path.read_text()), None
    except FileNotFoundError:
        return None, "missing"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        return None, f"unreadable ({type(err).__name__}: {err})"


def _listed(indices: np.ndarray) -> tuple[list[int], int]:
    return np.asarray(indices[:MAX_LISTED]).astype(int).tolist(), int(np.size(indices))


def validate_store(path: str | os.PathLike, *, progress: bool | None = None) -> list[Violation]:
    """All violations of the store at ``path`` (empty when it is valid).

    Args:
        path: Store directory.
        progress: Show a progress bar over the sample blocks (default: only on a terminal).
    """
    path = Path(path)
    out: list[Violation] = []
    if not path.is_dir():
        return [Violation("store_missing", f"{path} is not a directory")]
    root, err = _read_json(path / "zarr.json")
    if root is None:
        return [Violation("zarr_json_invalid", f"{path / 'zarr.json'} is {err}")]
    if root.get("zarr_format") != 3 or root.get("node_type") != "group":
        return [Violation("zarr_json_invalid", f"{path / 'zarr.json'} is not a zarr v3 group")]
    attrs = root.get("attributes") or {}
    missing_attrs = [k for k in REQUIRED_ATTRS if k not in attrs]
    if missing_attrs:
        out.append(Violation("attrs_missing", f"group attributes missing: {missing_attrs}"))
        if "committed" in missing_attrs or "roi_cells" in missing_attrs:
            return out
    if "schema_version" in attrs and attrs["schema_version"] not in KNOWN_SCHEMA_VERSIONS:
        return [
            *out,
            Violation(
                "schema_version_unknown",
                f"schema_version {attrs['schema_version']!r} is not one of {KNOWN_SCHEMA_VERSIONS}",
            ),
        ]
    if attrs.get("resplit_in_progress"):
        out.append(Violation("resplit_interrupted", "a resplit was interrupted; run it again to complete it"))
    try:
        n = int(attrs["committed"]["n_samples"])
        n_episodes = int(attrs["committed"]["n_episodes"])
        roi_cells = int(attrs["roi_cells"])
    except (KeyError, TypeError, ValueError) as err:
        return [*out, Violation("committed_invalid", f"committed marker or roi_cells unreadable ({err})")]
    capacity = attrs.get("bucket_capacity_m3")

    # ---- structure of every array, from its own zarr.json
    healthy: dict[str, zarr.Array] = {}
    chunk_lengths: dict[str, int] = {}
    consolidated = ((root.get("consolidated_metadata") or {}).get("metadata")) or {}
    for name, spec in ARRAYS.items():
        meta, err = _read_json(path / name / "zarr.json")
        if meta is None:
            kind = (
                "array_missing"
                if err == "missing" and not (path / name).exists()
                else "array_metadata_invalid"
            )
            out.append(Violation(kind, f"array {name!r}: {path / name / 'zarr.json'} is {err}"))
            continue
        problems = []
        shape = tuple(meta.get("shape") or ())
        expected = array_shape(spec, n, roi_cells)
        if len(shape) != len(expected) or shape[1:] != expected[1:]:
            problems.append(
                (
                    "array_wrong_shape",
                    f"shape {shape}, schema {spec.dims} needs (>= {n}, {', '.join(map(str, expected[1:]))})",
                )
            )
        elif shape[0] < n:
            problems.append(("committed_inconsistent", f"{shape[0]} samples, {n} committed"))
        try:
            arr = zarr.open_array(store=zarr.storage.LocalStore(path, read_only=True), path=name, mode="r")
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
        cons = consolidated.get(name)
        if cons is None or tuple(cons.get("shape") or ())[:1] != (n,):
            problems.append(
                (
                    "consolidated_stale",
                    "consolidated metadata does not give the committed "
                    f"{n} samples (readers such as xarray would see another count)",
                )
            )
        for kind, msg in problems:
            out.append(Violation(kind, f"array {name!r}: {msg}"))
        chunk_lengths[name] = int(arr.chunks[0])
        if not any(kind != "consolidated_stale" for kind, _ in problems):
            healthy[name] = arr
    if len(set(chunk_lengths.values())) > 1:
        out.append(Violation("chunks_inconsistent", f"sample-axis chunk lengths differ: {chunk_lengths}"))
    for entry in sorted(os.listdir(path)):
        if (path / entry / "zarr.json").is_file() and entry not in ARRAYS and entry != EPISODE_GROUP:
            out.append(Violation("unknown_array", f"{entry!r} is not an array of the schema"))

    # ---- the episode table
    table: dict[str, np.ndarray] = {}
    for name in (*EPISODE_COLUMNS, *(attrs.get("context_fields") or {})):
        try:
            col = zarr.open_array(
                store=zarr.storage.LocalStore(path, read_only=True), path=f"{EPISODE_GROUP}/{name}", mode="r"
            )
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
        if name in EPISODE_COLUMNS:
            table[name] = np.asarray(col[:n_episodes])
    expected_episode = expected_split = None
    if len(table) == len(EPISODE_COLUMNS):
        ids, first, counts = (
            table["id"],
            table["first_sample"].astype(np.int64),
            table["n_samples"].astype(np.int64),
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
        elif not np.isin(table["split"], (0, 1, 2)).all():
            out.append(Violation("episodes_table_invalid", "table split codes outside {0, 1, 2}"))
        else:
            expected_episode = np.repeat(ids, counts)
            expected_split = np.repeat(table["split"], counts)
        last = attrs["committed"].get("last_episode")
        if n_episodes and last is not None and int(last) != int(ids[-1]):
            out.append(
                Violation(
                    "committed_inconsistent", f"committed last_episode {last} but table ends at {ids[-1]}"
                )
            )

    # ---- values, block by block
    bytes_per_sample = sum(
        int(np.prod(array_shape(spec, 1, roi_cells))) * spec.dtype.itemsize for spec in ARRAYS.values()
    )
    chunk = max(chunk_lengths.values(), default=1)
    block = chunk * max(1, _BLOCK_BYTES // max(1, bytes_per_sample * chunk))
    group_split: dict[int, int] = {}
    leak: list[int] = []
    acc = NormAccumulator()
    can_norm = all(k in healthy for k in (*NORM_INPUTS, "split"))
    found: list[Violation] = []
    # tqdm's disable=None hides the bar when stderr is not a terminal.
    blocks = tqdm(
        range(0, n, block),
        desc=f"validate {path.name}",
        unit="block",
        leave=False,
        disable=None if progress is None else not progress,
    )
    for start in blocks:
        stop = min(start + block, n)
        data = {name: np.asarray(arr[start:stop]) for name, arr in healthy.items()}
        found += check_samples(data, bucket_capacity_m3=capacity, start=start)
        split = data.get("split")
        if split is not None:
            bad = np.flatnonzero(split > 2)
            if bad.size:
                found.append(Violation("split_invalid", "split must be 0, 1 or 2", *_listed(bad + start)))
        episode = data.get("episode")
        if split is not None and episode is not None:
            for e, s, i in zip(episode.tolist(), split.tolist(), range(start, stop), strict=True):
                if group_split.setdefault(e, s) != s:
                    leak.append(i)
        if expected_episode is not None and episode is not None:
            bad = np.flatnonzero(episode != expected_episode[start:stop])
            if bad.size:
                found.append(
                    Violation(
                        "episodes_table_invalid",
                        "episode ids differ from the episode table",
                        *_listed(bad + start),
                    )
                )
        if expected_split is not None and split is not None:
            bad = np.flatnonzero(split != expected_split[start:stop])
            if bad.size:
                found.append(
                    Violation(
                        "episodes_table_invalid",
                        "split differs from the episode table",
                        *_listed(bad + start),
                    )
                )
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
    out += merge_violations(found)

    # ---- normalization from the train split
    if can_norm and "norm" in attrs:
        fresh = acc.norm(bucket_capacity_m3=capacity, tau_h_m=attrs.get("tau_h_m"))
        problems = norm_close(attrs["norm"], fresh)
        if problems:
            out.append(
                Violation(
                    "norm_stale",
                    "stored norm differs from the train split: "
                    + "; ".join(problems[:4])
                    + (f" (+{len(problems) - 4} more)" if len(problems) > 4 else ""),
                    [],
                    len(problems),
                )
            )
        if "norm_accumulator" in attrs:
            try:
                from_acc = NormAccumulator.from_dict(attrs["norm_accumulator"]).norm(
                    bucket_capacity_m3=capacity, tau_h_m=attrs.get("tau_h_m")
                )
                acc_problems = norm_close(from_acc, fresh)
            except (KeyError, TypeError, ValueError) as exc:
                acc_problems = [f"unreadable ({exc})"]
            if acc_problems:
                out.append(
                    Violation(
                        "norm_accumulator_stale",
                        "stored norm accumulator differs from the train "
                        "split (the next append would write a wrong norm): " + acc_problems[0],
                        [],
                        len(acc_problems),
                    )
                )
    return out
