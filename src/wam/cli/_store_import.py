"""What the ``wam import`` commands share: their arguments, and the store they print once rebuilt."""

from __future__ import annotations

import argparse
from collections.abc import Callable

__all__ = ["add_arguments", "run"]


def add_arguments(parser: argparse.ArgumentParser, *, source_help: str) -> None:
    parser.add_argument("source", help=source_help)
    parser.add_argument("--out", required=True, help="new store directory (must not exist)")


def run(args: argparse.Namespace, importer: Callable) -> int:
    """Rebuild the store ``args.out`` from ``args.source`` with ``importer(source, out)``; print it."""
    store = importer(args.source, args.out)
    print(f"{store.path}: {store.n} samples, {store.n_episodes} episodes ({store.domain})")
    return 0
