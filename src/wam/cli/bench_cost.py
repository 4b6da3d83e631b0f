"""``wam bench cost``: the wall time of a MinSlope generation run, from measured scaling points.

Reads the record of ``wam bench minslope --workers 1,2,... --record FILE``, fits the cost model of
:mod:`wam.datagen.cost` and prints its inputs (the measured points and the machine) and the
predicted time of a run of ``--scoops`` on ``--hosts`` hosts like the measured one with ``--workers``
processes each.
"""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("bench", "cost")
HELP = "predict the wall time of a MinSlope generation run from measured scaling points"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("record", help="JSON written by wam bench minslope --workers 1,2 --record FILE")
    parser.add_argument("--scoops", type=options.count(1), default=1_000_000, help="scoops of the run")
    parser.add_argument("--workers", type=options.count(1), default=None,
                        help="worker processes per host (default: the measured host's cores)")
    parser.add_argument("--hosts", type=options.count(1), default=1,
                        help="hosts like the measured one (a Dask cluster; one writer on the client)")
    parser.add_argument("--cores", type=options.count(1), default=None,
                        help="cores per host (default: the measured host's)")


def run(args: argparse.Namespace) -> int:
    from wam.datagen.cost import fit_cost_model, load_record

    points, host, settings = load_record(args.record)
    model = fit_cost_model(points, cores=int(host["cores"]))
    cores = args.cores or model.cores
    workers = args.workers or cores
    print(f"measured on {host['cpu']}, {host['cores']} cores (ROI {settings.get('roi_side_m', '?')} m, "
          f"{settings.get('episodes', '?')} episodes x {settings.get('scoops_per_episode', '?')} scoops):")
    for p in points:
        print(f"  K = {p.workers}: {p.scoops} scoops in {p.seconds:.1f} s = {p.rate:.1f} scoops/s "
              f"(load average {p.load_average:.2f})")
    print(f"model: c_w = {1e3 * model.worker_cpu_s:.2f} ms of worker CPU a scoop, c_s = "
          f"{1e3 * model.writer_cpu_s:.2f} ms of writer CPU (at most {model.writer_limit():.0f} scoops/s), "
          f"e = {model.efficiency:.2f}, t_0 = {model.start_s:.1f} s")
    ideal = model.ideal_rate(workers, hosts=args.hosts, cores=cores)
    bound = "the writer" if ideal >= model.writer_limit() else "the workers"
    run_of = f"{args.scoops} scoops with {workers} workers x {args.hosts} host(s) of {cores} cores"
    seconds = model.seconds(args.scoops, workers, hosts=args.hosts, cores=cores)
    print(f"{run_of}: {model.rate(workers, hosts=args.hosts, cores=cores):.1f} scoops/s, {seconds:.0f} s = "
          f"{seconds / 3600:.2f} h at the measured e (limited by {bound})")
    # e holds the host's other load when measured; an idle host with balanced workers comes near 1.
    best = model.start_s + args.scoops / ideal
    print(f"{run_of}: {ideal:.1f} scoops/s, {best:.0f} s = {best / 3600:.2f} h at e = 1 (an idle host)")
    return 0
