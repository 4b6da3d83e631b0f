"""``wam table``: the paper's prediction tables from evaluated runs (markdown, CSV, PNG)."""

from __future__ import annotations

import argparse

from wam.train.tables import KINDS

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = "table"
HELP = "render the architecture, spatial, input-ablation or cross-domain table from evaluated runs"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders (or metrics_*.json files)")
    parser.add_argument("--kind", required=True, choices=KINDS, help="which of the paper's tables")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--split", default=None, choices=("val", "test", "train"),
                        help="metrics split (default: val; test for cross-domain)")


def run(args: argparse.Namespace) -> int:
    from wam.train.tables import write_table

    paths = write_table(args.kind, args.runs, args.out, split=args.split)
    print(paths["markdown"].read_text())
    for role, path in paths.items():
        print(f"wrote {role}: {path}")
    return 0
