"""Store exports of ``wam export STORE --format hf|hdf5 --out PATH``, registered with :mod:`wam.export.runs`.

- ``store`` + ``hdf5``: one ``.h5`` file (:func:`wam.interop.export_hdf5`);
- ``store`` + ``hf``: a Hugging Face dataset folder of parquet shards and a dataset card
  (:func:`wam.interop.export_hf`), optionally uploaded to a Hub dataset repository.

Both are written beside ``out`` and renamed into place, so a failed export leaves nothing half-written;
``wam import hdf5|hf`` rebuilds the store from either.
"""

from __future__ import annotations

from pathlib import Path

from wam.errors import InputError
from wam.export.runs import register_exporter

__all__: list[str] = []


def _export_hdf5(path: Path, out: Path, *, overwrite: bool = False, push: str | None = None) -> dict:
    from wam.interop import export_hdf5
    from wam.schemas.store import SampleStore

    if push:
        raise InputError("--push is for --format hf only")
    store = SampleStore.open(path)
    written = export_hdf5(store, out, overwrite=overwrite)
    return {"kind": "store", "format": "hdf5", "out": str(written), "samples": store.n,
            "episodes": store.n_episodes}


def _export_hf(path: Path, out: Path, *, licence: str | None = None, shard_mb: float = 256.0,
               overwrite: bool = False, push: str | None = None) -> dict:
    from wam.interop import export_hf, hub_token, push_hf
    from wam.schemas.store import SampleStore

    if not shard_mb > 0:
        raise InputError(f"--shard-mb must be positive, got {shard_mb}")
    store = SampleStore.open(path)
    token = hub_token(push) if push else None  # before the export: fail fast
    written = export_hf(store, out, licence=licence,
                        shard_bytes=int(shard_mb * (1 << 20)), overwrite=overwrite)
    manifest = {"kind": "store", "format": "hf", "out": str(written), "samples": store.n,
                "episodes": store.n_episodes}
    if push:
        manifest["pushed"] = str(push_hf(written, push, token=token))
    return manifest


register_exporter("store", "hdf5", _export_hdf5)
register_exporter("store", "hf", _export_hf)
