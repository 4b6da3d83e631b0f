"""``wam convert field-logs BAG... --out STORE``: loader ROS2 bags to a sample store."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("convert", "field-logs")
HELP = "convert real-loader ROS2 bags (mcap or sqlite3) into a sample store, one episode per loading event"
DESCRIPTION = (
    "Read ROS2 bags of a wheel loader (LiDAR PointCloud2, RTK Odometry/PoseStamped, boom and bucket "
    "JointState, volume labels from a topic or a sidecar CSV, extrinsics from /tf_static or a "
    "calibration YAML; which topic is which comes from a log profile, see docs/field-logs.md), segment "
    "them into loading events, build the pre- and post-scoop height maps (post ICP-aligned to pre) and "
    "the bucket trajectory through the loader's kinematic model, and write a store that `wam validate` "
    "accepts. Prints the events found and skipped with the reason for each; a fatal error leaves no store, "
    "and a run that was killed is resumed by the same command."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", metavar="BAG", help="rosbag2 directories or .mcap/.db3 files")
    parser.add_argument(
        "--out", required=True, help="store directory to create (or one a killed run of this command left)"
    )
    parser.add_argument("--profile", default=None, help="log profile YAML (default: the built-in profile)")
    parser.add_argument(
        "--report", default=None, metavar="FILE", help="write the JSON report of every event (mkdir -p)"
    )
    parser.add_argument(
        "--salvage",
        action="store_true",
        help="read a bag whose MCAP file was cut off (a recorder killed mid-write) up to its last complete "
        "chunk, convert the events that end before the cut and report what was dropped",
    )
    parser.add_argument(
        "--workers",
        type=options.count(1),
        default=1,
        help="threads that build events (ICP, gridding, samples) while the bag is read; the store is the "
        "same for any number",
    )
    options.add_progress(parser, quiet_help="print nothing but errors (no progress, no event summary)")


def run(args: argparse.Namespace) -> int:
    from wam.adapters.field.convert import convert_field_logs

    report = convert_field_logs(
        args.bags,
        out=args.out,
        profile=args.profile,
        report_path=args.report,
        progress=options.progress(args),
        salvage=args.salvage,
        workers=args.workers,
    )
    if not args.quiet:
        print(report.summary())
        print(f"store: {args.out}")
    return 0
