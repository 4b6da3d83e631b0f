"""``wam import hdf5 FILE --out STORE``: rebuild a sample store from a ``wam export --format hdf5`` file."""

from __future__ import annotations

import argparse

COMMAND = ("import", "hdf5")
HELP = "rebuild a sample store from an HDF5 file written by `wam export --format hdf5`"
DESCRIPTION = (
    "Read an HDF5 file written by `wam export --format hdf5` and write a new sample store with the "
    "same arrays, splits and episode contexts."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="exported .h5 file")
    parser.add_argument("--out", required=True, help="new store directory (must not exist)")


def run(args: argparse.Namespace) -> int:
    from wam.interop import import_hdf5

    store = import_hdf5(args.source, args.out)
    print(f"{store.path}: {store.n} samples, {store.n_episodes} episodes ({store.domain})")
    return 0
