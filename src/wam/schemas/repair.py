"""Repair what can be re-derived in a store, and migrate a store of the previous schema version.

:func:`repair_store` (``wam validate --repair``) drops what a killed writer left past the commit marker
(temporary files, chunks of uncommitted samples), rewrites the consolidated metadata from the arrays'
own, and recomputes the norm and its accumulator from the train split. It changes no committed sample;
what it cannot re-derive (a damaged committed chunk, a wrong dtype, a leaking split) stays reported.

:func:`migrate_store` (``wam migrate``) rewrites a store of an older schema version (1.0 or 2.0) as the
current one: the same episodes, splits, context and provenance, appended by the current writer (what
each version added: checksummed chunks and content digests in 2.0; flat attributes, ``stats.json``
and the ``x``/``y`` coordinates in 3.0), checked array by array against the original before it
replaces it.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import numpy as np

from wam.errors import StoreError
from wam.schemas.atomic_store import remove_stale_temp_files
from wam.schemas.sample import ARRAYS, SCHEMA_VERSION, WRITER_ARRAYS
from wam.schemas.stats import NORM_INPUTS, NormAccumulator
from wam.schemas.store import EPISODE_COLUMNS, EPISODE_GROUP, SampleStore, StoreWriter
from wam.schemas.store.integrity import arrays_of_version
from wam.schemas.store.layout import KNOWN_SCHEMA_VERSIONS, MIGRATABLE_SCHEMA_VERSIONS, chunk_count
from wam.schemas.validate import validate_store

__all__ = ["migrate_store", "repair_store"]

_REDERIVED = {
    "norm_stale",
    "norm_accumulator_stale",
    "norm_invalid",
    "consolidated_stale",
    "consolidated_mismatch",
}
_MIGRATE_BATCH = 64  # episodes per commit while migrating
# What each schema version added, as the migration message names it.
_ADDED_BY = (
    ("2.0", "checksummed chunks, content digests"),
    ("3.0", "flat attributes, norm accumulator in stats.json, x/y coordinates in metres"),
)


def _drop_chunks_past(path: Path, n: int, n_episodes: int) -> int:
    """Delete the chunk files of samples (or episode rows) past the commit marker; count them."""
    count = 0
    names = [(name, n) for name in ARRAYS] + [
        (f"{EPISODE_GROUP}/{e.name}", n_episodes) for e in _columns(path)
    ]
    for name, rows in names:
        chunk_dir = path / name / "c"
        if not chunk_dir.is_dir():
            continue
        try:
            grid = json.loads((path / name / "zarr.json").read_text())["chunk_grid"]
            chunk = int(grid["configuration"]["chunk_shape"][0])
        except (OSError, ValueError, KeyError, TypeError, IndexError):
            continue
        last = chunk_count(rows, chunk)
        for entry in chunk_dir.iterdir():
            if entry.name.isdigit() and int(entry.name) >= last:
                count += sum(1 for f in entry.rglob("*") if f.is_file()) if entry.is_dir() else 1
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
    return count


def _columns(path: Path):
    table = path / EPISODE_GROUP
    return [e for e in table.iterdir() if e.is_dir()] if table.is_dir() else []


def _train_accumulator(w: StoreWriter) -> NormAccumulator:
    """The train split's accumulator, episode by episode in table order: the writer's floats exactly."""
    acc = NormAccumulator()
    e = w.n_episodes
    table = {k: np.asarray(w._table[k][:e]) for k in ("first_sample", "n_samples", "split")}
    for a, k, code in zip(table["first_sample"], table["n_samples"], table["split"], strict=True):
        if code == 0:
            acc.add(**{name: w._arrays[name][int(a) : int(a) + int(k)] for name in NORM_INPUTS})
    return acc


def repair_store(path: str | os.PathLike) -> list[str]:
    """Repair the store at ``path``; returns what was done (empty: nothing to repair).

    Raises:
        StoreError: the store cannot be opened for writing (its metadata is damaged beyond re-deriving).
    """
    path = Path(path)
    before = {v.kind for v in validate_store(path, progress=False)}
    done: list[str] = []
    with StoreWriter.resume(path) as w:  # holds the writer lock; truncates to the marker
        temps = remove_stale_temp_files(path)
        past = _drop_chunks_past(path, w.n_samples, w.n_episodes)
        if temps:
            done.append(f"removed {temps} temporary file(s) of a killed writer")
        attrs = dict(w._attrs)
        if before & {"norm_stale", "norm_accumulator_stale", "norm_invalid"}:
            acc = _train_accumulator(w)
            norm = acc.norm(bucket_capacity_m3=attrs["bucket_capacity_m3"], tau_h_m=attrs["tau_h_m"])
            attrs["norm"], attrs["norm_accumulator"] = norm, acc.to_dict()
            w._acc = acc
            done.append(f"recomputed the norm from the {norm['n_train_samples']} train samples")
        if before & _REDERIVED:
            w._docs.clear()
            w._commit(attrs)
            if before & {"consolidated_stale", "consolidated_mismatch"}:
                done.append("rewrote the consolidated metadata from the arrays' own")
    if past:
        done.append(f"dropped {past} chunk file(s) past the commit marker")
    return done


def _context_value(value):
    return value.item() if isinstance(value, np.generic) else value


def migrate_store(path: str | os.PathLike) -> str:
    """Rewrite a store of an older schema version as the current one, in place; returns what was done.

    Raises:
        StoreError: the store is of no version this wam can migrate, or the rewritten arrays differ.
    """
    path = Path(path)
    old = SampleStore.open(path, schema_versions=(*MIGRATABLE_SCHEMA_VERSIONS, *KNOWN_SCHEMA_VERSIONS))
    if old.schema_version in KNOWN_SCHEMA_VERSIONS:
        return f"{path}: already schema_version {old.schema_version}; nothing to migrate"
    attrs = old.attrs
    new = path.parent / f".{path.name}.migrating-{os.getpid()}"
    shutil.rmtree(new, ignore_errors=True)
    split = attrs.get("split") or {}
    table = old.episodes_table()
    fields = list(attrs.get("context_fields") or {})
    names = [n for n in arrays_of_version(old.schema_version) if n not in WRITER_ARRAYS]
    try:
        with StoreWriter(
            new,
            domain=attrs["domain"],
            roi_cells=old.roi_cells,
            resolution_m=old.resolution_m,
            roi_size_m=old.roi_size_m,
            bucket_capacity_m3=old.bucket_capacity_m3,
            tau_h_m=old.tau_h_m,
            provenance=old.provenance,
            split_seed=int(split.get("seed", 0)),
            split_fractions=split.get("fractions", (0.6, 0.2, 0.2)),
            chunk_samples=old.chunk_samples,
        ) as w:
            for b in range(0, old.n_episodes, _MIGRATE_BATCH):
                rows = range(b, min(b + _MIGRATE_BATCH, old.n_episodes))
                ids, samples, contexts, splits = [], [], [], []
                for e in rows:
                    a, k = int(table["first_sample"][e]), int(table["n_samples"][e])
                    ids.append(int(table["id"][e]))
                    samples.append({name: old.read(name, slice(a, a + k)) for name in names})
                    contexts.append({f: _context_value(table[f][e]) for f in fields} or None)
                    splits.append(int(table["split"][e]))
                w.append_episodes(ids, samples, contexts=contexts, splits=splits)
            final = dict(w._attrs)
            final["split"] = dict(split) if split else final["split"]
            w._commit(final)
        migrated = SampleStore.open(new)
        for name in arrays_of_version(old.schema_version):
            if not np.array_equal(
                old.read(name), migrated.read(name), equal_nan=ARRAYS[name].dtype.kind == "f"
            ):
                raise StoreError(f"{path}: migration changed array {name!r}; the store is left as it was")
        new_table = migrated.episodes_table()
        for col in (*EPISODE_COLUMNS, *fields):
            if not np.array_equal(np.asarray(table[col]), np.asarray(new_table[col])):
                raise StoreError(
                    f"{path}: migration changed episode column {col!r}; the store is left as it was"
                )
        aside = path.parent / f".{path.name}.schema-{old.schema_version}-{os.getpid()}"
        os.rename(path, aside)
        os.rename(new, path)
        shutil.rmtree(aside, ignore_errors=True)
    finally:
        with contextlib.suppress(OSError):
            shutil.rmtree(new)
    added = [what for version, what in _ADDED_BY if old.schema_version < version]
    return (
        f"{path}: migrated schema_version {old.schema_version} -> {SCHEMA_VERSION} "
        f"({old.n} samples, {old.n_episodes} episodes; {'; '.join(added)})"
    )
