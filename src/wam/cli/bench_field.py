"""``wam bench field``: how long converting a simulated loader log takes, and how well it recovers truth."""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from wam.cli import options

COMMAND = ("bench", "field")
HELP = "time `convert field-logs` on a simulated loader log (default 1,000 events) and print the figure"
DESCRIPTION = (
    "Generate a simulated loader log (or reuse one with --bag), convert it, and print the conversion "
    "time, events per second, the projected time of a 1,000-event log, and the recovery figures "
    "against the log's ground truth (terrain MAE on valid cells, volume error vs label noise)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--events", type=options.count(1), default=1000, help="events of the generated log")
    options.add_seed(parser, help="seed of the generated log")
    parser.add_argument("--bag", default=None, help="convert this simulated bag instead of generating one")
    parser.add_argument(
        "--cloud-rate-hz",
        type=options.positive,
        default=None,
        help="generate a continuous log: every LiDAR also scans at this rate all the time (default: "
        "keyframe scans only)",
    )
    parser.add_argument(
        "--workdir", default=None, help="where to put the log and store (default: a temp dir)"
    )
    parser.add_argument("--keep", action="store_true", help="keep the generated log and store")
    parser.add_argument(
        "--workers", type=options.count(1), default=1, help="threads of `convert field-logs --workers`"
    )


def run(args: argparse.Namespace) -> int:
    from wam.adapters.field.convert import convert_field_logs
    from wam.datagen.field_sim.recovery import recovery_metrics

    work = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="wam-bench-field-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        if args.bag is None:
            from wam.datagen.field_sim.log import FieldSimOptions, simulate_field_log
            from wam.datagen.field_sim.minslope_source import MinSlopeScoops

            rate = f"-c{args.cloud_rate_hz:g}hz" if args.cloud_rate_hz else ""
            bag = work / f"field-{args.events}-s{args.seed}{rate}"
            t0 = time.perf_counter()
            simulate_field_log(bag, MinSlopeScoops(seed=args.seed), events=args.events, seed=args.seed,
                               options=FieldSimOptions(cloud_rate_hz=args.cloud_rate_hz))
            print(f"generated {args.events} events in {time.perf_counter() - t0:.1f} s: {bag}")
        else:
            bag = Path(args.bag)
        store = work / (bag.name + ".store")
        shutil.rmtree(store, ignore_errors=True)
        t0, cpu0 = time.perf_counter(), time.process_time()
        report = convert_field_logs([bag], out=store, workers=args.workers)
        seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        # The rate counts converted events only: skipped stretches (no scoop) cost little.
        n = len(report.converted)
        print(report.summary())
        rate = n / seconds if seconds > 0 else float("inf")
        size = sum(f.stat().st_size for f in ([bag] if bag.is_file() else bag.iterdir()))
        print(
            f"convert field-logs: {n} events converted in {seconds:.1f} s ({rate:.2f} events/s, "
            f"{size / 1e9:.2f} GB of bag, {size / 1e6 / seconds:.0f} MB/s); "
            f"1,000 events: {1000 / rate:.0f} s (target <= 300 s)"
        )
        # CPU time of this process (all its threads): the figure that a busy machine disturbs least.
        per_event = cpu / max(n, 1)
        print(
            f"cpu time: {cpu:.1f} s ({per_event:.3f} s/event, {args.workers} worker(s)); 1,000 events: "
            f"{1000 * per_event:.0f} CPU-s (target <= 300 s on one core)"
        )
        try:
            m = recovery_metrics(bag, store)
            print(
                f"recovery: pre-scoop MAE {m['pre_mae_m']:.3f} m, post-scoop MAE {m['post_mae_m']:.3f} m "
                f"(p95 {m['pre_p95_m']:.3f} m, {m['valid_cells_per_event']:.0f} valid cells/event); "
                f"volume MAE {m['volume_mae_m3']:.3f} m^3 vs label noise {m['label_mae_m3']:.3f} m^3"
            )
        except Exception as err:  # a real bag has no truth: the timing still stands
            print(f"recovery: not measured ({err})")
    finally:
        if not args.keep and args.workdir is None:
            shutil.rmtree(work, ignore_errors=True)
    return 0
