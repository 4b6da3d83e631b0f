"""``wam import hdf5 FILE --out STORE``: rebuild a sample store from a ``wam export --format hdf5`` file."""

from __future__ import annotations

import argparse

from wam.cli import _store_import

COMMAND = ("import", "hdf5")
HELP = "rebuild a sample store from an HDF5 file written by `wam export --format hdf5`"
DESCRIPTION = (
    "Read an HDF5 file written by `wam export --format hdf5` and write a new sample store with the "
    "same arrays, splits and episode contexts."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _store_import.add_arguments(parser, source_help="exported .h5 file")


def run(args: argparse.Namespace) -> int:
    from wam.interop import import_hdf5

    return _store_import.run(args, import_hdf5)
