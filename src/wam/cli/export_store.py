"""The store side of ``wam export STORE --format hf|hdf5 --out PATH``: options and the run.

``wam export`` (models and stores) adds these options with :func:`add_store_export_options` and hands
a store export to :func:`run_store_export`. The namespace it reads: ``source`` (the store directory),
``format`` (``hf`` or ``hdf5``), ``out``, and the options added here.
"""

from __future__ import annotations

import argparse

__all__ = ["STORE_FORMATS", "add_store_export_options", "run_store_export"]

STORE_FORMATS = ("hf", "hdf5")


def add_store_export_options(parser: argparse.ArgumentParser, *, with_common: bool = False) -> None:
    """Add the store-export options to ``parser``.

    Args:
        parser: The ``wam export`` parser.
        with_common: Also add the positional ``source`` and ``--format``/``--out`` (for a parser that
            does not define them already).
    """
    if with_common:
        parser.add_argument("source", help="sample store directory")
        parser.add_argument("--format", required=True, choices=STORE_FORMATS, help="export format")
        parser.add_argument("--out", required=True, help="output folder (hf) or .h5 file (hdf5)")
    group = parser.add_argument_group("store exports (--format hf|hdf5)")
    group.add_argument("--licence", "--license", dest="licence", default=None,
                       help="hf: dataset-card licence id such as cc-by-4.0 (default: the store "
                       "provenance's, else 'unknown')")
    group.add_argument("--push", metavar="REPO", default=None,
                       help="hf: also upload the folder to this Hub dataset repository (needs HF_TOKEN "
                       "or `huggingface-cli login`)")
    group.add_argument("--shard-mb", type=float, default=256.0,
                       help="hf: uncompressed megabytes of samples per parquet shard (default 256)")
    group.add_argument("--overwrite", action="store_true", help="replace an existing output")


def run_store_export(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.interop import export_hdf5, export_hf, hub_token, push_hf
    from wam.schemas.store import SampleStore

    store = SampleStore.open(args.source)
    if args.format == "hdf5":
        if args.push:
            raise InputError("--push is for --format hf only")
        path = export_hdf5(store, args.out, overwrite=args.overwrite)
        print(f"{path}: {store.n} samples, {store.n_episodes} episodes (HDF5)")
        return 0
    if args.format != "hf":
        raise InputError(f"--format {args.format}: a store exports as one of {', '.join(STORE_FORMATS)}")
    if not args.shard_mb > 0:
        raise InputError(f"--shard-mb must be positive, got {args.shard_mb}")
    token = hub_token(args.push) if args.push else None  # before the export: fail fast
    out = export_hf(store, args.out, licence=args.licence, shard_bytes=int(args.shard_mb * (1 << 20)),
                    overwrite=args.overwrite)
    print(f"{out}: {store.n} samples, {store.n_episodes} episodes (parquet shards + dataset card)")
    if args.push:
        print(f"pushed to {push_hf(out, args.push, token=token)}")
    return 0
