"""``wam bench minslope``: end-to-end MinSlope throughput (simulate + ROI conversion + store write).

With several worker counts (``--workers 1,2,4``) it measures the scaling curve: every count simulates
the same episodes (their number a multiple of the largest count, so no worker idles at the end for
want of an episode), checks that every count wrote the same samples, fits the cost model of
:mod:`wam.datagen.cost` and can save the points (``--record``, read by ``wam bench cost``) and the
curve (``--plot``).
"""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("bench", "minslope")
HELP = "measure MinSlope scoops/s end to end (simulate, convert, write) against worker count"

PER_EPISODE = 100  # scoops per benchmark episode at most


def _counts(text: str) -> list[int]:
    parse = options.count(1)
    counts = [parse(part) for part in text.split(",") if part.strip()]
    if not counts:
        raise argparse.ArgumentTypeError(f"expected worker counts such as 1,2,4, got {text!r}")
    return sorted(set(counts))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--workers", type=_counts, default=[2], metavar="K[,K...]",
                        help="simulation processes; several counts (1,2,4) measure the scaling curve")
    parser.add_argument("--scoops", type=options.count(1), default=2000, help="scoops to simulate (about)")
    options.add_roi(parser)
    options.add_seed(parser)
    parser.add_argument("--out", default=None, help="store directory (default: a temporary one, removed); "
                        "with several worker counts, one store per count in it (workers-K)")
    parser.add_argument("--record", default=None, metavar="JSON",
                        help="write the measured points, the machine and the settings here (wam bench cost)")
    parser.add_argument("--plot", default=None, metavar="PNG", help="draw scoops/s against workers here")


def run(args: argparse.Namespace) -> int:
    import shutil
    import tempfile
    import time
    from pathlib import Path

    import numpy as np

    from wam.datagen.cost import ScalingPoint, fit_cost_model, machine, plot_scaling, write_record
    from wam.datagen.minslope.generate import GenerateConfig, generate
    from wam.errors import InputError
    from wam.schemas.store import SampleStore

    if args.out and Path(args.out).exists():
        raise InputError(f"{args.out}: exists; the bench writes new stores (a resumed one simulates nothing)")
    roi = options.roi_name(args.roi)
    largest = max(args.workers)
    needed = max(largest, -(-args.scoops // PER_EPISODE))
    episodes = -(-needed // largest) * largest
    per_episode = min(PER_EPISODE, -(-args.scoops // episodes))
    config = GenerateConfig(episodes=episodes, seed=args.seed, roi=roi, max_scoops=per_episode)
    points, stores = [], []
    tmp = Path(tempfile.mkdtemp(prefix="wam-bench-minslope-"))
    try:
        # Warm the JIT caches first so compile time does not count (the workers fork from here).
        warm = GenerateConfig(episodes=1, seed=args.seed + 1, roi=roi, max_scoops=3)
        generate(tmp / "warm", warm, progress=False)
        for k in args.workers:
            base = Path(args.out) if args.out else tmp
            out = base / f"workers-{k}" if len(args.workers) > 1 or not args.out else base
            t0 = time.perf_counter()
            summary = generate(out, config, workers=k, progress=False)
            wall = time.perf_counter() - t0
            load = machine()["load_average"]
            point = ScalingPoint(workers=k, scoops=summary["scoops"], seconds=summary["seconds"],
                                 start_s=wall - summary["seconds"], cpu_s=summary["cpu_s"],
                                 load_average=load[0] if load else float("nan"))
            points.append(point)
            store = SampleStore.open(out)
            stores.append((store.read("digest"), store.norm))
            _print_point(point, roi_side_m=args.roi, wall=wall)
            if not args.out:
                shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    same = all(np.array_equal(d, stores[0][0]) and n == stores[0][1] for d, n in stores)
    host = machine()
    model = fit_cost_model(points, cores=host["cores"])
    if len(points) > 1:
        base = points[0]
        print("minslope: workers  scoops/s  speed-up  efficiency  load average")
        for p in points:
            speedup = p.rate / base.rate
            print(f"minslope: {p.workers:7d}  {p.rate:8.1f}  {speedup:8.2f}  "
                  f"{speedup * base.workers / p.workers:10.2f}  {p.load_average:12.2f}")
        print(f"minslope: same samples for every worker count: {'yes' if same else 'NO'}")
    print(f"minslope: cost model: workers {1e3 * model.worker_cpu_s:.2f} ms CPU a scoop, writer "
          f"{1e3 * model.writer_cpu_s:.2f} ms (limit {model.writer_limit():.0f} scoops/s), efficiency "
          f"{model.efficiency:.2f}, pool start {model.start_s:.1f} s ({host['cpu']}, {host['cores']} cores)")
    settings = {"roi_side_m": args.roi, "episodes": episodes, "scoops_per_episode": per_episode,
                "seed": args.seed, "same_samples": bool(same)}
    if args.record:
        write_record(args.record, points=points, host=host, settings=settings)
    if args.plot:
        title = (f"wam bench minslope, ROI {args.roi} m, {episodes} x {per_episode} scoops\n"
                 f"{host['cpu']}, {host['cores']} cores, load average "
                 f"{min(p.load_average for p in points):.1f}-{max(p.load_average for p in points):.1f}")
        plot_scaling(args.plot, points, model, title=title)
    return 0 if same else 1


def _print_point(point, *, roi_side_m: int, wall: float) -> None:
    n = max(point.scoops, 1)
    # CPU time per scoop and stage (process time: workers for simulate/policy/convert/check, the writer
    # process for write) tells where the time goes even on a loaded machine, where wall time lies.
    stages = "  ".join(f"{stage} {1e3 * seconds / n:.2f}" for stage, seconds in point.cpu_s.items())
    total = 1e3 * sum(point.cpu_s.values()) / n
    print(f"minslope: CPU ms/scoop: {stages}  (total {total:.2f}; load average {point.load_average:.2f})")
    print(f"minslope: {point.scoops} scoops in {point.seconds:.1f} s with {point.workers} workers "
          f"(simulate + policy + convert + check + write, ROI {roi_side_m} m; {wall - point.seconds:.1f} s "
          f"more to start and stop them): {point.rate:.1f} scoops/s")
