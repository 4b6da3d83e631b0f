"""``wam import hf DIR --out STORE``: rebuild a sample store from a ``wam export --format hf`` folder."""

from __future__ import annotations

import argparse

COMMAND = ("import", "hf")
HELP = "rebuild a sample store from a Hugging Face folder written by `wam export --format hf`"
DESCRIPTION = (
    "Read the parquet shards, episode table and wam_store.json of an exported folder (a local folder, "
    "or a Hub dataset downloaded with `huggingface-cli download --repo-type dataset REPO --local-dir "
    "DIR`) and write a new sample store with the same arrays, splits and episode contexts."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("source", help="exported folder (holds wam_store.json)")
    parser.add_argument("--out", required=True, help="new store directory (must not exist)")


def run(args: argparse.Namespace) -> int:
    from wam.interop import import_hf

    store = import_hf(args.source, args.out)
    print(f"{store.path}: {store.n} samples, {store.n_episodes} episodes ({store.domain})")
    return 0
