"""``wam plan train-sac``: train the SAC baseline on ``wam/MinSlope-v0`` (resumable, time-boxable).

Its flags are the fields of :class:`wam.plan.sac.SacSettings` (see :mod:`wam.cli.options`).
"""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "train-sac")
HELP = "train the SAC baseline with the paper's settings (resumes from RUN)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from wam.plan.sac import SacSettings

    parser.add_argument("--out", required=True, help="run directory (resumed when it holds a checkpoint)")
    steps = options.count(1)
    options.add_config(
        parser, SacSettings,
        flags={"total_steps": "--steps", "learning_starts": "--warmup", "buffer_size": "--buffer"},
        types={"total_steps": steps, "learning_starts": options.count(0), "buffer_size": steps,
               "batch_size": steps, "hidden": steps, "save_every": steps, "learning_rate": options.positive,
               "gamma": options.fraction, "tau": options.fraction},
    )
    options.add_device(parser)
    options.add_time_budget(parser)
    options.add_progress(parser)


def run(args: argparse.Namespace) -> int:
    from wam.plan.sac import SacSettings, train_sac

    settings = options.config_from_args(SacSettings, args)
    rec = train_sac(args.out, settings=settings, device=args.device, time_budget_s=args.time_budget_s,
                    progress=options.progress(args), log=(lambda *_: None) if args.quiet else print)
    return 0 if rec.get("done") or args.time_budget_s is not None else 1
