"""The root attributes of a store as flat, netCDF-serialisable values, and the norm accumulator file.

Inside wam the root attributes are a nested mapping (``split``, ``norm``, ``committed`` are dicts,
``provenance`` and ``context_fields`` free-form). On disk (schema 3.0) they are flat, so that
``xarray.open_zarr(store).to_netcdf(...)`` writes them as they are:

- ``split``, ``norm`` and ``committed`` become ``split_seed``, ``norm_mean``, ``committed_n_samples``
  ... (``split`` alone would clash with the ``split`` variable); ``norm_channels`` is one
  space-separated string;
- ``provenance`` and ``context_fields`` are JSON strings (their contents are free-form);
- a None is left out (``bucket_capacity_m3`` of a store without a known capacity, a norm value
  before any train sample) and reads back as None; a bool is stored as 0/1.

The norm's mergeable accumulator (histograms, tens of kilobytes) is no attribute: it lives in
``stats.json`` beside the arrays, and the root names it by ``norm_accumulator_digest``. A commit
writes ``stats.json`` (holding the new accumulator and the one the current root names) before the
root, so a writer killed between the two leaves a root whose accumulator is still in the file; the
writer's close leaves only the current one.

:func:`decode_attrs` also passes the nested attributes of a 1.0 or 2.0 store through unchanged, so
``wam migrate`` reads them with the same reader.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from wam.schemas.atomic_store import atomic_write_bytes

__all__ = [
    "DIGEST_KEY",
    "STATS_FILE",
    "decode_attrs",
    "encode_attrs",
    "load_accumulator",
    "write_accumulator",
]

STATS_FILE = "stats.json"
_STATS_FORMAT = "wam-norm-accumulator"
DIGEST_KEY = "norm_accumulator_digest"
# Nested attributes stored as ``<group>_<key>``, with the keys each one has.
_GROUPS: dict[str, tuple[str, ...]] = {
    "split": ("seed", "fractions", "method"),
    "committed": ("n_samples", "n_episodes", "last_episode"),
    "norm": ("channels", "mean", "std", "s_H", "s_V", "s_V_source", "tau_h_m", "n_train_samples",
             "train_digest"),
}
_JSON_KEYS = ("provenance", "context_fields")
_OPTIONAL = ("bucket_capacity_m3",)  # None when left out


def _flat_value(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, list | tuple):
        return [math.nan if v is None else _flat_value(v) for v in value]
    return value


def encode_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The on-disk (flat) form of nested root ``attrs``; the accumulator is left out (see above)."""
    out: dict[str, Any] = {}
    for key, value in attrs.items():
        if key == "norm_accumulator" or value is None:
            continue
        if key in _GROUPS and isinstance(value, Mapping):
            for sub, v in value.items():
                if v is None:
                    continue
                if key == "norm" and sub == "channels" and isinstance(v, list | tuple):
                    v = " ".join(map(str, v))
                out[f"{key}_{sub}"] = _flat_value(v)
        elif key in _JSON_KEYS:
            out[key] = json.dumps(value, sort_keys=True, allow_nan=False)
        else:
            out[key] = _flat_value(value)
    return out


def _nested_value(value: Any) -> Any:
    if isinstance(value, list):
        return [None if isinstance(v, float) and math.isnan(v) else v for v in value]
    return value


def decode_attrs(raw: Mapping[str, Any]) -> dict[str, Any]:
    """The nested attributes of a store's on-disk root attributes (any schema version)."""
    out: dict[str, Any] = {}
    prefixes = {f"{g}_{k}": (g, k) for g, keys in _GROUPS.items() for k in keys}
    for key, value in raw.items():
        if key in prefixes and not isinstance(raw.get(prefixes[key][0]), Mapping):
            group, sub = prefixes[key]
            if group == "norm" and sub == "channels" and isinstance(value, str):
                value = value.split()
            out.setdefault(group, {})[sub] = _nested_value(value)
        elif key in _JSON_KEYS and isinstance(value, str):
            try:
                out[key] = json.loads(value)
            except ValueError:
                out[key] = value  # reported by the validator as the value it is
        else:
            out[key] = value
    if DIGEST_KEY in raw:  # a flat (3.0) root: left-out values read back as None
        for group in ("committed", "norm"):
            if group in out:
                for sub in _GROUPS[group]:
                    out[group].setdefault(sub, None)
        for key in _OPTIONAL:
            out.setdefault(key, None)
    return out


def _digest(accumulator: Mapping) -> str:
    data = json.dumps(accumulator, sort_keys=True, allow_nan=True).encode()
    return hashlib.blake2b(data, digest_size=8).hexdigest()


def _read_stats(root: Path) -> list[dict]:
    try:
        doc = json.loads((Path(root) / STATS_FILE).read_text())
        entries = doc["accumulators"] if doc.get("format") == _STATS_FORMAT else None
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return []
    return [e for e in entries if isinstance(e, dict)] if isinstance(entries, list) else []


def write_accumulator(root: Path, accumulator: Mapping, keep: str | None, *, durable: bool) -> str:
    """Write ``stats.json`` with ``accumulator`` and the one of digest ``keep``; returns the new digest.

    A commit calls it before the root is replaced with ``keep`` = the digest the current root names, so
    the file holds both until then; the writer's close keeps only the current one (the same bytes
    however the appends were batched or resumed).
    """
    digest = _digest(accumulator)
    entries = [{"digest": digest, "accumulator": dict(accumulator)}]
    if keep and keep != digest:
        entries += [e for e in _read_stats(root) if e.get("digest") == keep][:1]
    doc = {"format": _STATS_FORMAT, "accumulators": entries}
    atomic_write_bytes(Path(root) / STATS_FILE, json.dumps(doc, allow_nan=True).encode(), durable=durable)
    return digest


def load_accumulator(root: Path, raw: Mapping[str, Any]) -> dict | None:
    """The accumulator the on-disk root attributes ``raw`` name (a 2.0 store: the attribute itself).

    None when ``stats.json`` is missing or unreadable, holds no accumulator of that digest, or the
    accumulator's content does not give its digest.
    """
    if DIGEST_KEY not in raw:
        acc = raw.get("norm_accumulator")
        return acc if isinstance(acc, dict) else None
    want = raw[DIGEST_KEY]
    for entry in _read_stats(root):
        acc = entry.get("accumulator")
        if entry.get("digest") == want and isinstance(acc, dict) and _digest(acc) == want:
            return acc
    return None
