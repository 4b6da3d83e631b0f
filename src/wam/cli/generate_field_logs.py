"""``wam generate field-logs --out BAG --events N --seed S``: a simulated loader log and its truth."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("generate", "field-logs")
HELP = "simulate a loader digging a MinSlope pile and write its sensor log as a ROS2 bag (+ ground truth)"
DESCRIPTION = (
    "Drive a loader through N scoops of a MinSlope pile and record what its sensors would: three "
    "LiDARs ray-cast against the terrain (beam pattern, range noise, dropouts, occlusion by the pile "
    "and the bucket), the RTK pose with drift and noise, boom and bucket angles with noise and "
    "quantisation, and noisy (sometimes missing) volume labels, as a standard ROS2 bag; the ground "
    "truth (true height maps, volumes, bucket paths, event times) is written beside it as BAG.truth.npz."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="rosbag2 directory to create (must not exist)")
    parser.add_argument("--events", type=options.count(1), required=True, help="number of loading events")
    options.add_seed(parser, help="seed of piles, policy and sensor errors")
    parser.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="rosbag2 storage")
    parser.add_argument("--material", default="iron_ore_fines", help="MinSlope material of the pile")
    parser.add_argument(
        "--cloud-rate-hz",
        type=options.positive,
        default=None,
        help="every LiDAR also scans at this rate all the time (a continuous log; default: keyframes only)",
    )
    options.add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from wam.datagen.field_sim.log import FieldSimOptions, simulate_field_log, truth_path
    from wam.datagen.field_sim.minslope_source import MinSlopeScoops

    source = MinSlopeScoops(seed=args.seed, material_name=args.material)
    out = simulate_field_log(
        args.out,
        source,
        events=args.events,
        seed=args.seed,
        options=FieldSimOptions(storage=args.storage, cloud_rate_hz=args.cloud_rate_hz),
        progress=options.progress(args),
    )
    if not args.quiet:
        print(f"bag: {out} ({args.events} events, {args.storage}); truth: {truth_path(out)}")
    return 0
