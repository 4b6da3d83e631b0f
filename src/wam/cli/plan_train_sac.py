"""``wam plan train-sac``: train the SAC baseline on ``wam/MinSlope-v0`` (resumable, time-boxable)."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "train-sac")
HELP = "train the SAC baseline with the paper's settings (resumes from RUN)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, help="run directory (resumed when it holds a checkpoint)")
    parser.add_argument("--steps", type=int, default=300_000, help="environment interactions in all")
    parser.add_argument("--warmup", type=int, default=20_000, help="random-action steps before updates")
    parser.add_argument("--buffer", type=int, default=250_000, help="replay-buffer capacity")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--save-every", type=int, default=25_000)
    parser.add_argument("--time-budget", type=float, default=None, help="seconds; stop resumably after it")


def run(args: argparse.Namespace) -> int:
    from wam.plan.sac import SacSettings, train_sac

    settings = SacSettings(
        total_steps=args.steps,
        learning_starts=args.warmup,
        buffer_size=args.buffer,
        seed=args.seed,
        save_every=args.save_every,
    )
    rec = train_sac(
        args.out, settings=settings, device=args.device, time_budget_s=args.time_budget, progress=None
    )
    return 0 if rec.get("done") or args.time_budget is not None else 1
