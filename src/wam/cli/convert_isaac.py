"""``wam convert isaac STAGE_OR_DIR... --out STORE``: Isaac Sim particle stages (USD) to a sample store."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("convert", "isaac")
HELP = "convert Isaac Sim particle stages (USD, one episode per stage) into a sample store"
DESCRIPTION = (
    "Read USD stages of a particle scoop run (a particle set's physxParticle:simulationPoints, points or "
    "PointInstancer positions at every time sample; the bucket prim's xform time samples; metersPerUnit "
    "and upAxis honoured), find the scoops in the bucket's motion, rasterise the pre- and post-scoop "
    "maps from the particles, take the load as the particles inside the bucket at the end of the lift, "
    "and write a store. A profile YAML names the prims and thresholds (docs/dem.md). A fatal error "
    "leaves no store."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("stages", nargs="+", metavar="STAGE_OR_DIR",
                        help=".usd/.usda/.usdc files or folders of them")
    parser.add_argument("--out", required=True, help="store directory to create (must not exist)")
    parser.add_argument("--profile", default=None, metavar="PROFILE.yaml",
                        help="stage profile (prims, units)")
    options.add_quiet(parser, help="print nothing but errors (no summary)")


def run(args: argparse.Namespace) -> int:
    import sys

    from wam.adapters.isaac.convert import convert_isaac

    summary = convert_isaac(args.stages, out=args.out, profile=args.profile,
                            log=None if args.quiet else (lambda s: print(s, file=sys.stderr)))
    if not args.quiet:
        print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes from "
              f"{summary['stages']} stages to {args.out} ({len(summary['skipped'])} motions skipped)")
    return 0
