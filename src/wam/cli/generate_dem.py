"""``wam generate dem``: Warp DEM scoops on MinSlope pile sections, into a sample store."""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("generate", "dem")
HELP = "simulate granular scoops with the Warp DEM (spheres) and write a sample store"
DESCRIPTION = (
    "Simulate episodes of scoops on working-face sections of MinSlope piles with a Warp discrete-element "
    "model (spheres, spring-dashpot contacts with friction history, rolling resistance, cohesion; the "
    "bucket mesh as a kinematic collider), many piles per launch (--envs), and write them through the "
    "shared adapter. A killed run resumes at the first episode batch not yet stored. --usd-out also "
    "writes each episode as a USD stage that `wam convert isaac` reads. --scheduler runs the batches on a "
    "Dask cluster (GPU workers declare `--resources GPU=1`). The first run compiles Warp "
    "kernels into $WARP_CACHE_PATH (default ~/.cache/wam/warp)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="store directory (resumed when it exists), or an fsspec "
                        "URL (s3://BUCKET/PATH ...): written in a local stage folder and published there")
    parser.add_argument("--episodes", type=options.count(1), default=4,
                        help="episodes (one pile section each)")
    parser.add_argument("--scoops", type=options.count(1), default=4, help="scoops per episode")
    options.add_device(parser)
    parser.add_argument("--radius", type=options.positive, default=None,
                        help="mean sphere radius [m] (default 0.25 on cpu, 0.1 on cuda)")
    parser.add_argument("--envs", type=options.count(1), default=1, help="piles simulated together")
    options.add_seed(parser)
    parser.add_argument("--section", type=options.positive, default=12.0,
                        help="side of the simulated section [m]")
    parser.add_argument("--settle", type=options.positive, default=3.0,
                        help="longest settle after a scoop [s]")
    options.add_roi(parser, sides_m=(5, 10))
    parser.add_argument("--usd-out", default=None, metavar="DIR", help="also write one USD stage per episode")
    options.add_scheduler(parser, tasks="batches of --envs piles (each on a GPU worker on CUDA)")
    options.add_progress(parser, quiet_help="print nothing but errors (no per-scoop lines, no summary)")


def resolve_device(device: str) -> str:
    """``auto``: the first CUDA device when Warp sees one, else the CPU; others are checked."""
    from wam.datagen.warp_env import device_name, init_warp

    if device == "auto":
        init_warp()
        import warp as wp

        return "cuda" if wp.get_cuda_device_count() > 0 else "cpu"
    return device_name(device)


def run(args: argparse.Namespace) -> int:
    from wam.datagen.dem.generate import generate_dem
    from wam.schemas.store.remote import staged_output

    # On a cluster the workers' devices count, not this host's: a named device is taken as given.
    device = args.device if args.scheduler and args.device != "auto" else resolve_device(args.device)
    radius = args.radius if args.radius is not None else (0.1 if device.startswith("cuda") else 0.25)
    with staged_output(args.out) as out:
        summary = generate_dem(out, episodes=args.episodes, scoops=args.scoops, device=device,
                               radius_m=radius, envs=args.envs, seed=args.seed, section_m=args.section,
                               roi=options.roi_name(args.roi),
                               settle_s=args.settle, usd_out=args.usd_out, scheduler=args.scheduler,
                               log=(lambda msg: None) if args.quiet else None,
                               progress=None if options.progress(args) else False)
    if not args.quiet:
        counts = ", ".join(map(str, summary["particles_per_pile"]))
        print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes to {args.out} in "
              f"{summary['wall_s']:.0f} s ({counts} spheres per pile); loaded "
              f"{summary['loaded_m3']:.2f} m^3, map volume drop {summary['map_drop_m3']:.2f} m^3")
    return 0
