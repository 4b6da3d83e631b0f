"""``wam train``: train a world model on a sample store into a run folder (resumable)."""

from __future__ import annotations

import argparse

from wam.cli.config_file import add_config_option, resolve_config
from wam.datasets.channels import INPUT_SETS

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = "train"
HELP = "train a world model (dignet-l, unet, ...) on a sample store"
DESCRIPTION = ("Train a world model f(H, n, m, d) -> (delta_h, V) on the train split of a store, with early "
               "stopping on its val split. The run folder holds weights, config, normalization and history; "
               "re-running the same command resumes it. --config FILE.yaml reads any option from a file "
               "(keys as the option names); options on the command line override it.")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="sample store (zarr folder)")
    parser.add_argument("--model", default="dignet-l", help="architecture name (see `wam models`)")
    parser.add_argument("--out", required=True, help="run folder to create or resume")
    parser.add_argument("--epochs", type=int, default=100, help="maximum epochs (default 100)")
    parser.add_argument("--batch-size", type=int, default=32, help="batch size per process (default 32)")
    parser.add_argument("--lr", type=float, default=1e-3, help="AdamW learning rate (default 1e-3)")
    parser.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    parser.add_argument("--inputs", default="H+N+A", choices=list(INPUT_SETS), help="input channels")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--time-budget-s", type=float, default=None,
                        help="stop resumably before an epoch would end past this many seconds")
    parser.add_argument("--compile", action="store_true", help="torch.compile the model")
    parser.add_argument("--compile-mode", default="default", help="torch.compile mode")
    parser.add_argument("--patience", type=int, default=10, help="early-stopping patience in epochs")
    parser.add_argument("--data-mode", default="auto", choices=("auto", "resident", "stream"),
                        help="hold the split on the device, or stream it by chunks")
    parser.add_argument("--no-balance", action="store_true", help="plain shuffling instead of group balance")
    parser.add_argument("--cuda-graphs", action=argparse.BooleanOptionalAction, default=True,
                        help="capture the whole training step in a CUDA graph (CUDA only; default on)")
    parser.add_argument("--channels-last", action=argparse.BooleanOptionalAction, default=False,
                        help="NHWC memory format on CUDA (default off: measured slower)")
    add_config_option(parser)


def run(args: argparse.Namespace) -> int:
    from wam.train.config import TrainConfig
    from wam.train.trainer import train

    resolve_config(args)

    config = TrainConfig(model=args.model, data=args.data, inputs=args.inputs, epochs=args.epochs,
                         batch_size=args.batch_size, lr=args.lr, seed=args.seed, device=args.device,
                         compile=args.compile, compile_mode=args.compile_mode,
                         early_stop_patience=args.patience, data_mode=args.data_mode,
                         balanced=not args.no_balance, time_budget_s=args.time_budget_s,
                         cuda_graphs=args.cuda_graphs, channels_last=args.channels_last)
    result = train(config, out=args.out)
    print(f"{result.run_dir}: {result.status}, {result.epochs_completed} epochs, best val loss "
          f"{result.best_val_loss:.5f} (epoch {result.best_epoch})")
    return 0
