"""``wam import hf DIR --out STORE``: rebuild a sample store from a ``wam export --format hf`` folder."""

from __future__ import annotations

import argparse

from wam.cli import _store_import

COMMAND = ("import", "hf")
HELP = "rebuild a sample store from a Hugging Face folder written by `wam export --format hf`"
DESCRIPTION = (
    "Read the parquet shards, episode table and wam_store.json of an exported folder (a local folder, "
    "or a Hub dataset downloaded with `huggingface-cli download --repo-type dataset REPO --local-dir "
    "DIR`) and write a new sample store with the same arrays, splits and episode contexts."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    _store_import.add_arguments(parser, source_help="exported folder (holds wam_store.json)")


def run(args: argparse.Namespace) -> int:
    from wam.interop import import_hf

    return _store_import.run(args, import_hf)
