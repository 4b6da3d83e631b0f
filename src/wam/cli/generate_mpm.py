"""``wam generate mpm``: Newton implicit-MPM scoops on MinSlope pile sections, into a sample store."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("generate", "mpm")
HELP = "simulate granular scoops with Newton's implicit MPM and write a sample store"
DESCRIPTION = (
    "Simulate episodes of scoops on 12 m x 12 m working-face sections of MinSlope piles with Newton's "
    "implicit MPM (SolverImplicitMPM), write them through the shared adapter, checkpoint after every "
    "scoop (a killed run resumes). --scheduler runs the batches on a Dask cluster (GPU workers declare "
    "`--resources GPU=1`). The first run compiles Warp kernels (minutes on a small CPU) into "
    "$WARP_CACHE_PATH (default ~/.cache/wam/warp)."
)


def add_solver_arguments(parser: argparse.ArgumentParser) -> None:
    """The device and solver flags shared with ``wam bench mpm``."""
    options.add_device(parser, help="Warp device: auto (the first CUDA device when Warp sees one, else "
                       "cpu), cpu, cuda or cuda:N; CUDA runs the fine solver preset, the CPU the coarse one")
    parser.add_argument("--spacing", type=options.positive, default=None, metavar="M",
                        help="particle spacing [m] (default: the preset's, 0.2 on the CPU, 0.1 on CUDA)")
    parser.add_argument("--envs", type=options.count(1), default=1,
                        help="piles simulated together in one model")
    parser.add_argument("--section", type=options.positive, default=12.0, metavar="M",
                        help="side of each simulated pile section [m]")
    parser.add_argument("--dt", type=options.positive, default=None, metavar="S",
                        help="time step [s] (default: the preset's, 1/30)")
    parser.add_argument("--iterations", type=options.count(1), default=None,
                        help="rheology iterations per step (default: the preset's)")
    options.add_seed(parser)


def solver_settings(args: argparse.Namespace, device: str):
    """The preset of ``device`` with the flags given on top."""
    from wam.datagen.mpm.settings import COARSE, FINE

    settings = FINE if device.startswith("cuda") else COARSE
    changes = {k: v for k, v in (("spacing_m", args.spacing), ("dt_s", args.dt),
                                 ("max_iterations", args.iterations)) if v is not None}
    return settings.with_(**changes)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="store directory (resumed when it exists), or an fsspec "
                        "URL (s3://BUCKET/PATH ...): written in a local stage folder and published there")
    parser.add_argument("--episodes", type=options.count(1), default=4,
                        help="episodes (one pile section each)")
    parser.add_argument("--scoops", type=options.count(1), default=4, help="scoops per episode")
    add_solver_arguments(parser)
    options.add_roi(parser, sides_m=(5, 10))
    options.add_scheduler(parser, tasks="batches of --envs piles (each on a GPU worker on CUDA)")
    options.add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from wam.datagen.mpm.generate import generate_mpm
    from wam.schemas.store.remote import staged_output

    device = options.warp_device(args.device)
    with staged_output(args.out) as out:
        summary = generate_mpm(out, episodes=args.episodes, scoops=args.scoops, device=device,
                               settings=solver_settings(args, device), envs=args.envs, seed=args.seed,
                               section_m=args.section, roi=options.roi_name(args.roi),
                               scheduler=args.scheduler, log=(lambda _m: None) if args.quiet else None,
                               progress=options.progress(args))
    if not args.quiet:
        counts = ", ".join(map(str, summary["particles_per_pile"]))
        print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes to {args.out} "
              f"in {summary['wall_s']:.0f} s ({counts} particles per pile)")
    return 0
