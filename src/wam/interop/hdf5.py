"""A sample store as one HDF5 file (h5py), readable without wam, and back.

Layout of the file::

    /                 root attributes of the store: numbers and strings as they are, nested values
                      (split, norm, provenance, committed, context_fields ...) as JSON strings;
                      ``wam_export = "hdf5"``
    /height, ...      every array of the schema, sample axis first, attributes ``units``,
                      ``description``, ``dimension_names``; ``split`` also ``flag_values`` and
                      ``flag_meanings``
    /episodes/...     the episode table (id, first_sample, n_samples, split, context columns)

Datasets are chunked one sample per chunk and gzip-compressed, so ``f["height"][i]`` reads one scoop.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from wam.errors import InputError
from wam.interop.rebuild import rebuild_store
from wam.schemas.sample import ARRAYS
from wam.schemas.store import EPISODE_COLUMNS, EPISODE_GROUP, SampleStore

__all__ = ["export_hdf5", "import_hdf5"]

_BLOCK = 256  # samples copied at a time: bounds memory on large stores


def _h5py():
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is in the io extra
        raise InputError("HDF5 export needs h5py: pip install 'wam[io]'") from None
    return h5py


def export_hdf5(store: SampleStore, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write every committed sample, the episode table and the attributes of ``store`` to ``path``.

    The file is written beside ``path`` and renamed into place, so it either is complete or absent.
    """
    h5py = _h5py()
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError(f"{path}: already exists (pass overwrite to replace it)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.writing-{os.getpid()}")
    try:
        with h5py.File(tmp, "w", track_order=True) as f:
            encoded = []
            for key, value in store.attrs.items():
                if isinstance(value, int | float | str) and not isinstance(value, bool):
                    f.attrs[key] = value
                else:
                    f.attrs[key] = json.dumps(value)
                    encoded.append(key)
            f.attrs["wam_export"] = "hdf5"
            f.attrs["wam_json_attrs"] = json.dumps(encoded)
            n = store.n
            for name, spec in ARRAYS.items():
                src = store.array(name)
                shape = (n, *src.shape[1:])
                ds = f.create_dataset(name, shape=shape, dtype=spec.dtype,
                                      chunks=(1, *shape[1:]) if n else None,
                                      compression="gzip" if n else None, track_times=False)
                for a in range(0, n, _BLOCK):
                    ds[a : min(n, a + _BLOCK)] = store.read(name, slice(a, min(n, a + _BLOCK)))
                # The store's own per-array attributes (units, long_name, CF flags, per-column units).
                for key, value in spec.attributes().items():
                    ds.attrs[key] = np.asarray(value, dtype=spec.dtype) if key == "flag_values" else value
                ds.attrs["description"] = spec.description
                ds.attrs["dimension_names"] = list(spec.dims)
            group = f.create_group(EPISODE_GROUP, track_order=True)
            for name, column in store.episodes_table().items():
                if column.dtype.kind in "TUO":
                    group.create_dataset(name, data=np.array([str(v) for v in column], dtype=object),
                                         dtype=h5py.string_dtype(), track_times=False)
                else:
                    group.create_dataset(name, data=column, track_times=False)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def import_hdf5(path: str | os.PathLike, out: str | os.PathLike) -> SampleStore:
    """Rebuild a sample store at ``out`` from a file written by :func:`export_hdf5`."""
    h5py = _h5py()
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise InputError(f"{path}: not an HDF5 file ({err})") from None
    with f:
        if f.attrs.get("wam_export") != "hdf5":
            raise InputError(f"{path}: not a wam HDF5 export (no wam_export attribute)")
        try:
            encoded = set(json.loads(f.attrs.get("wam_json_attrs", "[]")))
            attrs = {}
            for key, value in f.attrs.items():
                value = value.decode() if isinstance(value, bytes) else value
                value = value.item() if isinstance(value, np.generic) else value
                attrs[key] = json.loads(value) if key in encoded else value
        except (TypeError, json.JSONDecodeError) as err:
            raise InputError(f"{path}: an attribute is not valid JSON ({err})") from None
        missing = [n for n in ARRAYS if n not in f] + [
            f"{EPISODE_GROUP}/{c}" for c in EPISODE_COLUMNS if f"{EPISODE_GROUP}/{c}" not in f
        ]
        if missing:
            raise InputError(f"{path}: not a wam HDF5 export ({', '.join(missing)} missing)")
        table = {name: np.asarray(ds[()]) for name, ds in f[EPISODE_GROUP].items()}

        def read(name: str, a: int, b: int) -> np.ndarray:
            return np.asarray(f[name][a:b])

        return rebuild_store(out, attrs=attrs, table=table, read=read, source=str(path))
