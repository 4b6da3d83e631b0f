"""``wam fetch``: copy a released artefact into the local cache, checked, and print its folder."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "DESCRIPTION", "HELP", "add_arguments", "run"]

COMMAND = "fetch"
HELP = "fetch a released model or sample store into the local cache and print its folder"
DESCRIPTION = (
    "Copy artefact NAME from a release folder (written by wam release) into the cache and print the cached "
    "folder (stdout holds only the path: \"$(wam fetch NAME)\"). The source is --from, else "
    "WAM_ARTEFACTS_URL: a local folder or any fsspec URL (file://, https:// with aiohttp, s3:// with s3fs, "
    "hf:// with huggingface_hub). The cache is --cache, else WAM_CACHE, else ~/.cache/wam. Every file is "
    "checked against the manifest's size and SHA-256; a cached copy that matches is kept. WorldModel.load, "
    "ProposalModel.load, wam plan evaluate --world-model/--proposal also take a fetched artefact's name."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("name", nargs="?", default=None, help="artefact name (omit with --list)")
    parser.add_argument("--from", dest="source", default=None,
                        help="release folder or URL (default: $WAM_ARTEFACTS_URL)")
    parser.add_argument("--cache", default=None, help="cache folder (default: $WAM_CACHE or ~/.cache/wam)")
    parser.add_argument("--force", action="store_true", help="copy again even when the cached copy matches")
    parser.add_argument("--list", action="store_true", help="list the source's artefacts instead")


def run(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.release import artefact_source, fetch_artefact, read_manifest

    if args.list:
        source = artefact_source(args.source)
        for name, entry in sorted(read_manifest(source).items()):
            size = sum(f["bytes"] for f in entry["files"])
            print(f"{name}\t{entry['kind']}\t{size / 1e6:.1f} MB\t{entry.get('summary', '')}")
        return 0
    if args.name is None:
        raise InputError("name the artefact to fetch (or pass --list)")
    print(fetch_artefact(args.name, source=args.source, cache=args.cache, force=args.force))
    return 0
