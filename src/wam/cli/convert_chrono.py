"""``wam convert chrono DIR --out STORE``: folders of Chrono output frames to a sample store."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("convert", "chrono")
HELP = "convert Chrono::GPU / DEM-Engine output frames (CSV, HDF5, VTK tool meshes) into a sample store"
DESCRIPTION = (
    "Read a folder of Chrono output frames (Chrono::GPU WriteParticleFile CSV or HDF5, DEM-Engine "
    "WriteSphereFile / WriteClumpFile CSV; the tool as a VTK mesh per frame or a ChWriterCSV pose log; "
    "auto-detected, see docs/chrono.md), or a folder of such run folders (one episode each); cut the tool "
    "motion into scoops, rasterise the settled frames before and after each, count the load in the bucket "
    "at the end of the lift, and write a store that `wam validate` accepts. Prints the scoops converted "
    "and skipped with the reason for each; a fatal error leaves no store."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dir", metavar="DIR", help="a run folder of frames, or a folder of run folders")
    parser.add_argument("--out", required=True, help="store directory to create (must not exist)")
    parser.add_argument("--profile", default=None, help="Chrono profile YAML (default: the built-in profile)")
    parser.add_argument("--report", default=None, metavar="FILE", help="write the JSON report of every scoop")
    options.add_quiet(parser, help="print nothing but errors (no summary)")


def run(args: argparse.Namespace) -> int:
    from wam.adapters.chrono import convert_chrono

    report = convert_chrono(args.dir, out=args.out, profile=args.profile, report_path=args.report)
    if not args.quiet:
        print(report.summary())
        print(f"store: {args.out}")
    return 0
