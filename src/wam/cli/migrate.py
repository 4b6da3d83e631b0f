"""``wam migrate STORE``: rewrite a store of the previous schema version as the current one, in place."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = "migrate"
HELP = "rewrite a store of the previous schema version (1.0) as the current one, in place"
DESCRIPTION = (
    "Rewrite a sample store of schema version 1.0 as the current version: the same episodes, splits, "
    "context and provenance, with a checksum on every chunk and a content digest per sample. The "
    "rewritten arrays are compared with the original before it is replaced; a store already current "
    "is left as it is."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", metavar="STORE", help="store directory")


def run(args: argparse.Namespace) -> int:
    from wam.schemas.repair import migrate_store

    print(migrate_store(args.path))
    return 0
