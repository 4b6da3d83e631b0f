"""``wam bench minslope``: end-to-end MinSlope throughput (simulate + ROI conversion + store write)."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("bench", "minslope")
HELP = "measure MinSlope scoops/s end to end (simulate, convert, write) and print the figure"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=options.count(1), default=2, help="simulation processes")
    parser.add_argument("--scoops", type=options.count(1), default=2000, help="scoops to simulate (about)")
    options.add_roi(parser)
    options.add_seed(parser)
    parser.add_argument("--out", default=None, help="store directory (default: a temporary one, removed)")


def run(args: argparse.Namespace) -> int:
    import os
    import shutil
    import tempfile
    import time
    from pathlib import Path

    from wam.datagen.minslope.generate import GenerateConfig, generate

    roi = options.roi_name(args.roi)
    per_episode = 100
    episodes = max(args.workers, -(-args.scoops // per_episode))
    config = GenerateConfig(episodes=episodes, seed=args.seed, roi=roi, max_scoops=per_episode)
    # Warm the JIT caches first so compile time does not count.
    tmp = Path(tempfile.mkdtemp(prefix="wam-bench-minslope-"))
    try:
        warm = GenerateConfig(episodes=1, seed=args.seed + 1, roi=roi, max_scoops=3)
        generate(tmp / "warm", warm, progress=False)
        out = Path(args.out) if args.out else tmp / "bench"
        t0 = time.perf_counter()
        summary = generate(out, config, workers=args.workers, progress=False)
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n = max(summary["scoops"], 1)
    rate = summary["scoops"] / wall
    cpu = summary["cpu_s"]
    # CPU time per scoop and stage (process time: workers for simulate/policy/convert, the writer
    # process for write) tells where the time goes even on a loaded machine, where wall time lies.
    stages = "  ".join(f"{stage} {1e3 * seconds / n:.2f}" for stage, seconds in cpu.items())
    total = 1e3 * sum(cpu.values()) / n
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"minslope: CPU ms/scoop: {stages}  (total {total:.2f}; load average {load:.2f})")
    print(f"minslope: {summary['scoops']} scoops in {wall:.1f} s with {args.workers} workers "
          f"(simulate + policy + convert + write, ROI {args.roi} m): {rate:.0f} scoops/s")
    return 0
