"""``wam generate mpm``: Newton implicit-MPM scoops on MinSlope pile sections, into a sample store."""

from __future__ import annotations

import argparse

COMMAND = ("generate", "mpm")
HELP = "simulate granular scoops with Newton's implicit MPM and write a sample store"
DESCRIPTION = (
    "Simulate episodes of scoops on 12 m x 12 m working-face sections of MinSlope piles with Newton's "
    "implicit MPM (SolverImplicitMPM), write them through the shared adapter, checkpoint after every "
    "scoop (a killed run resumes). The first run compiles Warp kernels (minutes on a small CPU) into "
    "$WARP_CACHE_PATH (default ~/.cache/wam/warp)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="store directory (resumed when it exists)")
    parser.add_argument("--episodes", type=int, default=4, help="episodes (one pile section each)")
    parser.add_argument("--scoops", type=int, default=4, help="scoops per episode")
    parser.add_argument("--device", default="cpu", help="Warp device: cpu, cuda or cuda:N")
    parser.add_argument("--spacing", type=float, default=None,
                        help="particle spacing [m] (default 0.2 on cpu, 0.1 on cuda)")
    parser.add_argument("--envs", type=int, default=1, help="piles simulated together in one model")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--section", type=float, default=12.0, help="side of the simulated section [m]")
    parser.add_argument("--dt", type=float, default=None, help="time step [s] (default 1/30)")
    parser.add_argument("--iterations", type=int, default=None, help="rheology iterations per step")
    parser.add_argument("--roi", default="roi10", help="ROI preset of the samples (roi5, roi10)")


def run(args: argparse.Namespace) -> int:
    from wam.datagen.mpm.generate import generate_mpm
    from wam.datagen.mpm.settings import COARSE, FINE
    from wam.errors import InputError

    if args.episodes < 1 or args.scoops < 1 or args.envs < 1:
        raise InputError("--episodes, --scoops and --envs must be at least 1")
    settings = FINE if args.device.startswith("cuda") else COARSE
    changes = {}
    if args.spacing is not None:
        if not args.spacing > 0:
            raise InputError(f"--spacing must be positive, got {args.spacing}")
        changes["spacing_m"] = args.spacing
    if args.dt is not None:
        changes["dt_s"] = args.dt
    if args.iterations is not None:
        changes["max_iterations"] = args.iterations
    settings = settings.with_(**changes)
    summary = generate_mpm(args.out, episodes=args.episodes, scoops=args.scoops, device=args.device,
                           settings=settings, envs=args.envs, seed=args.seed, section_m=args.section,
                           roi=args.roi)
    counts = ", ".join(map(str, summary["particles_per_pile"]))
    print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes to {args.out} "
          f"in {summary['wall_s']:.0f} s ({counts} particles per pile)")
    return 0
