"""``wam validate PATH``: check every invariant of a sample store; exit 1 when any is broken.

``--repair`` first re-derives what can be (see :func:`wam.schemas.repair.repair_store`) and says what
it did; what remains is reported as usual."""

from __future__ import annotations

import argparse
import json

from wam.cli import options

COMMAND = "validate"
HELP = "check every invariant of a sample store (exit 1 and list the violations if any)"
DESCRIPTION = (
    "Check a sample store against the schema: array names, shapes, dtypes and dimension names; finite "
    "heights, normals and terrain change on valid cells; masks in {0,1}; dig depth >= 0 and 0 outside the "
    "sweep; unit normals; volume >= 0 and <= 1.5 x the bucket capacity; actions in [-1,1] or all NaN; "
    "group-disjoint splits; the episode table and the committed marker; the normalization recomputed "
    "from the train split; a checksum on every chunk, every committed chunk present, the consolidated "
    "metadata against the schema, the per-sample content digests and no scoop in two splits. Reads the "
    "store block by block (bounded memory). Lists each kind of violation with its count and first sample "
    "indices, and exits 1 if there is any. --repair drops what a killed writer left past the commit "
    "marker, rewrites stale consolidated metadata and recomputes a stale norm, then validates."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="store directory (a zarr v3 group written by wam), or its fsspec URL "
                                     "(s3://BUCKET/PATH ...; checked on a downloaded copy)")
    parser.add_argument("--json", action="store_true", help="print the violations as one JSON object")
    options.add_progress(parser, quiet_help="print nothing when the store is valid (violations are printed)")
    parser.add_argument("--repair", action="store_true", help="first repair what can be re-derived")


def run(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.schemas.store.remote import is_url
    from wam.schemas.validate import validate_store

    repaired: list[str] = []
    if args.repair and is_url(args.path):
        raise InputError(f"{args.path}: --repair needs a local store directory, not a URL")
    if args.repair:
        from wam.schemas.repair import repair_store

        repaired = repair_store(args.path)
        if not args.json:
            for line in repaired or ["nothing to repair"]:
                print(f"{args.path}: repair: {line}")
    violations = validate_store(args.path, progress=options.progress(args))
    if args.json:
        print(
            json.dumps(
                {
                    "path": str(args.path),
                    "valid": not violations,
                    "repaired": repaired,
                    "violations": [v.__dict__ for v in violations],
                },
                indent=2,
            )
        )
        return 1 if violations else 0
    if not violations:
        if not args.quiet:
            from wam.schemas.store import SampleStore

            store = SampleStore.open(args.path)
            print(f"{args.path}: valid ({store.n} samples, {store.n_episodes} episodes, {store.domain})")
        return 0
    print(f"{args.path}: {len(violations)} kind(s) of violation")
    for v in violations:
        print(f"  {v}")
    return 1
