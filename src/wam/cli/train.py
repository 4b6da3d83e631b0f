"""``wam train``: train a world model on a sample store into a run folder (resumable).

Its flags are the fields of :class:`wam.train.config.TrainConfig` (see :mod:`wam.cli.options`).
"""

from __future__ import annotations

import argparse

from wam.cli import options
from wam.cli.config_file import add_config_option, resolve_config
from wam.train.config import TrainConfig

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = "train"
HELP = "train a world model (dignet-l, unet, ...) on a sample store"
DESCRIPTION = ("Train a world model f(H, n, m, d) -> (delta_h, V) on the train split of a store, with early "
               "stopping on its val split. The run folder holds weights, config, normalization and history; "
               "re-running the same command resumes it. --config FILE.yaml reads any option from a file "
               "(keys as the option names); options on the command line override it.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="run folder to create or resume")
    options.add_config(parser, TrainConfig, required=("data",))
    options.add_progress(parser, quiet_help="print nothing but errors (no per-epoch lines, no summary)")
    parser.add_argument("--skip-checks", action="store_true", help="use a store its checks refuse")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from wam.errors import InputError
    from wam.progress import main_process
    from wam.schemas.validate import check_store
    from wam.train.models import MODELS
    from wam.train.trainer import train

    resolve_config(args)
    config = options.config_from_args(TrainConfig, args)
    if not args.skip_checks:
        check_store(config.data)
    if config.model not in MODELS:  # before the run folder is created
        raise InputError(f"--model {config.model!r} is not a model; known: {', '.join(sorted(MODELS))}")
    result = train(config, out=args.out, progress=options.progress(args), log=None if args.quiet else print)
    if not args.quiet and main_process():  # one summary from a multi-process (torchrun) run
        print(f"{result.run_dir}: {result.status}, {result.epochs_completed} epochs, best val loss "
              f"{result.best_val_loss:.5f} (epoch {result.best_epoch})")
    return 0
