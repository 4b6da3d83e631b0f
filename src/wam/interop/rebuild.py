"""Write a new store from a source's attributes, episode table and arrays (the one import path).

Every import (HDF5, Hugging Face) ends here, so the rebuilt store is written by the ordinary
:class:`~wam.schemas.store.StoreWriter`: each episode appended with its stored split and context, the
norm recomputed by the writer as for any store. The store is built in a hidden sibling directory and
renamed into place, so a failed import leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from wam.errors import InputError, StoreError
from wam.schemas.sample import ARRAYS, WRITER_ARRAYS
from wam.schemas.store import EPISODE_COLUMNS, SampleStore, StoreWriter

__all__ = ["WRITER_KEYS", "context_value", "rebuild_store"]

# Root attributes that are parameters of the writer (everything else is derived by it).
WRITER_KEYS = ("domain", "roi_cells", "resolution_m", "roi_size_m", "bucket_capacity_m3", "tau_h_m",
               "chunk_samples", "split", "provenance")


def context_value(value: Any, kind: str) -> Any:
    """A context cell as the Python type of its column kind (``bool``, ``str``, ``int64``, ``float64``)."""
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    if isinstance(value, np.generic):
        value = value.item()
    return {"bool": bool, "str": str, "int64": int, "float64": float}[kind](value)


def rebuild_store(
    out: str | os.PathLike,
    *,
    attrs: Mapping[str, Any],
    table: Mapping[str, np.ndarray],
    read: Callable[[str, int, int], np.ndarray],
    source: str,
) -> SampleStore:
    """Write the store ``out`` from a source's root ``attrs``, episode ``table`` and arrays.

    Args:
        out: The new store directory; must not exist.
        attrs: The source's root attributes (at least :data:`WRITER_KEYS` and ``context_fields``).
        table: The episode table: ``id``, ``first_sample``, ``n_samples``, ``split`` and the context
            columns named in ``attrs["context_fields"]``.
        read: ``read(name, start, stop)``: samples ``[start, stop)`` of schema array ``name``.
        source: The file or folder read, named in errors and recorded in the provenance.
    """
    out = Path(out)
    if out.exists():
        raise InputError(f"{out}: already exists; choose a new store path")
    missing = [k for k in WRITER_KEYS if k not in attrs] + [c for c in EPISODE_COLUMNS if c not in table]
    if missing:
        raise InputError(f"{source}: not a wam store export ({', '.join(missing)} missing)")
    fields = dict(attrs.get("context_fields") or {})
    split = dict(attrs["split"])
    provenance = dict(attrs["provenance"] or {})
    provenance.setdefault("imported_from", str(source))
    tmp = out.parent / f".{out.name}.importing-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with StoreWriter(
            tmp,
            domain=attrs["domain"],
            roi_cells=int(attrs["roi_cells"]),
            resolution_m=float(attrs["resolution_m"]),
            roi_size_m=float(attrs["roi_size_m"]),
            bucket_capacity_m3=attrs["bucket_capacity_m3"],
            tau_h_m=float(attrs["tau_h_m"]),
            provenance=provenance,
            split_seed=int(split.get("seed", 0)),
            split_fractions=split.get("fractions", (0.6, 0.2, 0.2)),
            chunk_samples=int(attrs["chunk_samples"]),
            roi_x_min_m=attrs.get("roi_x_min_m"),  # None (an export of an older store): the ROI convention
            roi_y_min_m=attrs.get("roi_y_min_m"),
        ) as writer:
            for e, eid in enumerate(np.asarray(table["id"]).tolist()):
                first, n = int(table["first_sample"][e]), int(table["n_samples"][e])
                # The writer derives the split column and the digests (a changed sample gets a new digest).
                samples = {name: read(name, first, first + n) for name in ARRAYS if name not in WRITER_ARRAYS}
                context = {name: context_value(table[name][e], kind) for name, kind in fields.items()}
                writer.append_episode(int(eid), samples, context=context or None,
                                      split=int(table["split"][e]))
        os.rename(tmp, out)
    except InputError:
        raise
    except (KeyError, ValueError, TypeError) as err:
        raise InputError(f"{source}: cannot rebuild a store ({type(err).__name__}: {err})") from None
    except StoreError as err:
        raise InputError(f"{source}: {err}") from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return SampleStore.open(out)
