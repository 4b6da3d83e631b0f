"""An appended episode checked and cast to the schema: sample arrays and per-episode context."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from wam.errors import InputError
from wam.schemas.sample import ARRAYS, WRITER_ARRAYS, array_shape

__all__ = ["coerce_samples", "context_kind", "flatten_context", "jsonable"]

def jsonable(obj: Any) -> Any:
    """JSON round trip (numpy scalars to Python); raises TypeError for what JSON cannot hold."""
    return json.loads(json.dumps(obj, default=lambda o: o.item() if isinstance(o, np.generic) else str(o)))


def flatten_context(context: Mapping, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in context.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_context(value, prefix=f"{name}."))
        elif isinstance(value, list | tuple):
            out[name] = json.dumps(jsonable(list(value)))
        else:
            out[name] = value.item() if isinstance(value, np.generic) else value
    return out


def context_kind(value: Any) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int64"
    if isinstance(value, float):
        return "float64"
    if isinstance(value, str):
        return "str"
    return None

def coerce_samples(samples: Mapping[str, np.ndarray], eid: int, *, roi_cells: int, where: str) -> dict:
    if "split" in samples:
        raise InputError(f"{where}: pass the split as append_episode(split=...), not as a sample array")
    if "digest" in samples:
        raise InputError(f"{where}: the writer computes the 'digest' array; do not pass it")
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
        if name in WRITER_ARRAYS:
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
