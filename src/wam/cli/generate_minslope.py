"""``wam generate minslope``: MinSlope height-field scoops with the behaviour policy, into a sample store.

Its flags are the fields of :class:`wam.datagen.minslope.generate.GenerateConfig` (see
:mod:`wam.cli.options`), with ``--roi`` the ROI side in metres.
"""

from __future__ import annotations

import argparse

from wam.cli import options

COMMAND = ("generate", "minslope")
HELP = "simulate MinSlope depletion episodes and write a sample store"
DESCRIPTION = (
    "Simulate MinSlope episodes (pile geometries x materials, geometry-disjoint train/val/test splits) "
    "with a behaviour policy mixing uniform admissible and stratum-targeted productive scoops, convert "
    "every scoop with the shared geometry core and write the store. Workers simulate whole episodes; one "
    "writer appends them in episode order, so the same seed gives identical arrays for any --workers, and "
    "a killed run resumes where it stopped. --scheduler runs the episodes on a Dask cluster."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from wam.datagen.minslope.generate import GenerateConfig

    parser.add_argument("--out", required=True, help="store directory (resumed when it exists), or an fsspec "
                        "URL (s3://BUCKET/PATH ...): written in a local stage folder and published there")
    parser.add_argument("--workers", type=options.count(1), default=1, help="simulation processes")
    options.add_scheduler(parser, tasks="episodes (instead of --workers)")
    options.add_config(parser, GenerateConfig, exclude=("roi",),
                       types={"episodes": options.count(1), "max_scoops": options.count(1),
                              "policy_mix": options.fraction})
    options.add_roi(parser)
    options.add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from wam.datagen.minslope.generate import GenerateConfig, generate
    from wam.schemas.store.remote import staged_output

    config = options.config_from_args(GenerateConfig, args, roi=options.roi_name(args.roi))
    with staged_output(args.out) as out:
        summary = generate(out, config, workers=args.workers, scheduler=args.scheduler,
                           progress=options.progress(args))
    if not args.quiet:
        strata = " ".join(f"{100 * s:.0f}%" for s in summary["strata"])
        print(f"wrote {summary['samples']} samples of {summary['episodes']} episodes to {args.out} "
              f"({summary['simulated_episodes']} simulated now, {summary['scoops_per_s']:.0f} scoops/s); "
              f"loaded-volume strata empty..full: {strata}")
    return 0
