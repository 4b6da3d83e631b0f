"""``wam release``: pack a trained run or a small sample store into a release folder, with its card."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "DESCRIPTION", "HELP", "add_arguments", "run"]

COMMAND = "release"
HELP = "pack a trained run (or a small sample store) into a release folder with a model card"
DESCRIPTION = (
    "Add artefact NAME to the release folder --out: a world-model run (wam train) or a proposal-model run "
    "(wam plan train-proposal) as its weights, config and metrics, or the first --samples samples of a "
    "store's test split as a store of its own; each with a generated card (README.md: architecture, "
    "parameters, the training store's provenance and split sizes, metrics, licence, how to load it) and an "
    "entry in --out/manifest.json (kind, files, SHA-256, bytes). Publish the folder anywhere fsspec reaches; "
    "wam fetch NAME --from URL (or WAM_ARTEFACTS_URL) copies an artefact back."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="a world-model run, a proposal-model run or a sample store")
    parser.add_argument("--name", required=True, help="artefact name, such as minslope-dignet-l")
    parser.add_argument("--out", required=True, help="release folder (created; other artefacts are kept)")
    parser.add_argument("--data", default=None,
                        help="world-model run: the store it was trained on, when not at its recorded path")
    parser.add_argument("--samples", type=options.count(1), default=64,
                        help="store: how many test-split samples the small store keeps")


def run(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.export import path_kind
    from wam.release import release_proposal, release_store, release_world_model

    kind = path_kind(args.path)
    if kind == "world-model":
        entry = release_world_model(args.path, name=args.name, out=args.out, data=args.data)
    elif kind == "proposal":
        entry = release_proposal(args.path, name=args.name, out=args.out)
    elif kind == "store":
        entry = release_store(args.path, name=args.name, out=args.out, samples=args.samples)
    else:
        raise InputError(f"{args.path}: an export folder is not released; release the run it was "
                         "exported from")
    size = sum(f["bytes"] for f in entry["files"])
    print(f"released {args.name} ({entry['kind']}: {entry['summary']}; {len(entry['files'])} files, "
          f"{size / 1e6:.1f} MB) to {args.out}/{args.name}, listed in {args.out}/manifest.json")
    return 0
