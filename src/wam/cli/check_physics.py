"""``wam check physics``: run each domain's physical credibility checks and print one table."""

from __future__ import annotations

import argparse
import sys

COMMAND = ("check", "physics")
HELP = "run each domain's physical checks (conservation, repose, symmetry, closure, fill) and print a table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--domain", action="append", default=None,
                        help="domain to check (repeatable; default: every domain with checks)")
    parser.add_argument("--size", default="small", choices=("small", "full"),
                        help="small: scenes of seconds (CI); full: the table of docs/physics.md")
    parser.add_argument("--json", default=None, metavar="OUT", help="also write the rows to this JSON file")


def run(args: argparse.Namespace) -> int:
    from wam.check.physics import format_table, run_checks, write_json

    rows = run_checks(domain=args.domain, size=args.size, progress=lambda line: print(line, file=sys.stderr))
    print(format_table(rows))
    if args.json:
        write_json(rows, args.json, size=args.size)
    failed = sum(not r.passed for r in rows)
    print(f"{len(rows) - failed} of {len(rows)} checks pass")
    return 1 if failed else 0
