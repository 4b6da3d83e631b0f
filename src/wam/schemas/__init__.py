"""wam.schemas: the sample schema and the zarr v3 sample store.

- :mod:`wam.schemas.sample`: array names, shapes, dtypes, dimension names (one source of truth).
- :mod:`wam.schemas.store`: :class:`StoreWriter` (crash-safe single writer), :class:`SampleStore`
  (read-only view of the committed samples), :func:`resplit`.
- :mod:`wam.schemas.validate`: :func:`validate_store`, every invariant of a store.
- :mod:`wam.schemas.synthetic`: :func:`synthetic_episode`, self-consistent test data.

Names are imported lazily so that ``import wam.schemas.sample`` stays light (no zarr); no torch here.
"""

from __future__ import annotations

import importlib

__all__ = [
    "ARRAYS",
    "SCHEMA_VERSION",
    "SPLIT_NAMES",
    "SampleStore",
    "StoreWriter",
    "Violation",
    "resplit",
    "synthetic_episode",
    "validate_store",
]

_WHERE = {
    "ARRAYS": "sample",
    "SCHEMA_VERSION": "sample",
    "SPLIT_NAMES": "sample",
    "SampleStore": "store",
    "StoreWriter": "store",
    "resplit": "store",
    "Violation": "invariants",
    "validate_store": "validate",
    "synthetic_episode": "synthetic",
}


def __getattr__(name: str):
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module 'wam.schemas' has no attribute {name!r}")
    return getattr(importlib.import_module(f"wam.schemas.{module}"), name)


def __dir__() -> list[str]:
    return sorted(__all__)
