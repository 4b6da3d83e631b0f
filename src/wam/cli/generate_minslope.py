"""``wam generate minslope``: MinSlope height-field scoops with the behaviour policy, into a sample store."""

from __future__ import annotations

import argparse

COMMAND = ("generate", "minslope")
HELP = "simulate MinSlope depletion episodes and write a sample store"
DESCRIPTION = (
    "Simulate MinSlope episodes (pile geometries x materials, geometry-disjoint train/val/test splits) "
    "with a behaviour policy mixing uniform admissible and stratum-targeted productive scoops, convert "
    "every scoop with the shared geometry core and write the store. Workers simulate whole episodes; one "
    "writer appends them in episode order, so the same seed gives identical arrays for any --workers, and "
    "a killed run resumes where it stopped."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="store directory (resumed when it exists)")
    parser.add_argument("--episodes", type=int, required=True, help="number of episodes")
    parser.add_argument("--workers", type=int, default=1, help="simulation processes")
    parser.add_argument("--seed", type=int, default=0, help="master seed (per-episode seeds derive from it)")
    parser.add_argument("--roi", default="10", help="ROI: 5, 10 or 60 (or roi5, roi10, global60)")
    parser.add_argument("--max-scoops", type=int, default=300, help="scoops per episode at most")
    parser.add_argument("--policy-mix", type=float, default=0.3,
                        help="fraction of uniform admissible actions (the rest are targeted heuristic ones)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from wam.datagen.minslope.generate import GenerateConfig, generate
    from wam.errors import InputError

    if args.workers < 1:
        raise InputError(f"--workers must be >= 1, got {args.workers}")
    config = GenerateConfig(episodes=args.episodes, seed=args.seed, roi=args.roi, max_scoops=args.max_scoops,
                            policy_mix=args.policy_mix)
    summary = generate(args.out, config, workers=args.workers, progress=False if args.no_progress else None)
    strata = " ".join(f"{100 * s:.0f}%" for s in summary["strata"])
    print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes to {args.out} "
          f"({summary['simulated_episodes']} simulated now, {summary['scoops_per_s']:.0f} scoops/s); "
          f"loaded-volume strata empty..full: {strata}")
    return 0
