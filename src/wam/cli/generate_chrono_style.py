"""``wam generate chrono-style``: pybullet sphere scoops written as Chrono output folders (and a store)."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("generate", "chrono-style")
HELP = "simulate rigid-sphere scoops with pybullet and write them as Chrono output files"
DESCRIPTION = (
    "Simulate episodes of scoops on MinSlope pile sections filled with rigid spheres (pybullet, headless; "
    "friction and rolling friction calibrated to the presets' angles of repose) and write each episode as "
    "a folder of Chrono output frames: Chrono::GPU CSV or HDF5, or DEM-Engine sphere CSV, with the bucket "
    "as a VTK mesh per frame and a ChWriterCSV pose log (docs/chrono.md). With --store the folders are "
    "converted at once with `wam convert chrono`'s reader. One process per episode; a killed run resumes."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="folder of the run folders (resumed when it exists)")
    parser.add_argument("--format", default="gpu-csv", choices=("gpu-csv", "gpu-hdf5", "deme-csv"),
                        help="Chrono output format of the particle frames")
    parser.add_argument("--episodes", type=options.count(1), default=2,
                        help="episodes (one pile section each)")
    parser.add_argument("--scoops", type=options.count(1), default=4, help="scoops per episode")
    parser.add_argument("--store", default=None, help="also convert into this sample store (resumed)")
    options.add_seed(parser)
    parser.add_argument("--workers", type=options.count(1), default=1,
                        help="simulation processes (one per episode)")
    parser.add_argument("--radius", type=options.positive, default=None,
                        help="mean sphere radius [m] (default 0.18)")
    parser.add_argument("--spread", type=options.fraction, default=None,
                        help="radii uniform in radius x (1 +- spread), in [0, 1) (deme-csv only; default 0.1 "
                             "there)")
    parser.add_argument("--section", type=options.positive, default=None,
                        help="side of the simulated section [m] (default 10)")
    options.add_quiet(parser, help="print nothing but errors (no per-episode log, no summary)")


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from wam.datagen.pybullet.episode import SimConfig
    from wam.datagen.pybullet.generate import generate_chrono_style

    config = SimConfig(spread=0.1 if args.format == "deme-csv" else 0.0)
    given = (("radius_m", args.radius), ("spread", args.spread), ("section_m", args.section))
    config = replace(config, **{k: v for k, v in given if v is not None})
    summary = generate_chrono_style(args.out, formats=args.format, episodes=args.episodes, scoops=args.scoops,
                                    store=args.store, seed=args.seed, workers=args.workers, config=config,
                                    log=(lambda _m: None) if args.quiet else None)
    if not args.quiet:
        per = summary["sim_s_per_episode"]
        rate = f", {sum(per) / len(per) / args.scoops:.0f} s per scoop" if per else ""
        print(f"{summary['simulated_episodes']} of {summary['episodes']} episodes simulated into {args.out} "
              f"in {summary['wall_s']:.0f} s{rate}"
              + (f"; {summary['scoops_stored']} scoop(s) stored in {args.store}" if args.store else ""))
    return 0
