"""``wam plan train-proposal``: train the conditional DDPM that proposes scoop actions.

Its training flags are the fields of the proposal model's training config (:mod:`wam.plan.diffusion`,
see :mod:`wam.cli.options`).
"""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "train-proposal")
HELP = "train the diffusion proposal model (coverage pretraining, then productive fine-tuning)"
DESCRIPTION = (
    "Train the conditional DDPM over the 7-D action on the MinSlope training split. --data is a Global-60 "
    "sample store (world-fixed workspace heights) or 'simulate' to roll behaviour episodes on the 24 x 4 "
    "training configurations (cached as RUN/transitions.npz, so a rerun skips the simulation)."
)


def _config_class():
    from wam.plan.diffusion import ProposalTrainConfig

    return ProposalTrainConfig


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="Global-60 STORE, or 'simulate'")
    parser.add_argument("--out", required=True, help="run directory to write")
    steps = options.count(1)
    options.add_config(parser, _config_class(),
                       types={"coverage_steps": options.count(0), "finetune_steps": options.count(0),
                              "batch_size": steps, "lr": options.positive,
                              "finetune_lr_scale": options.positive, "boost": options.positive})
    options.add_device(parser)
    parser.add_argument("--workers", type=options.count(1), default=None,
                        help="processes simulating behaviour episodes (default: the CPU count)")
    parser.add_argument("--max-scoops", type=steps, default=1600, help="scoop limit of a behaviour episode")
    parser.add_argument("--explore", type=options.fraction, default=0.3,
                        help="share of uniform random admissible actions in the behaviour episodes")
    options.add_progress(parser)
    parser.add_argument("--skip-checks", action="store_true", help="use a store its checks refuse")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from wam.plan.diffusion import ProposalData, train_proposal
    from wam.plan.proposal_data import load_transitions, save_transitions, simulate_training_data

    say = (lambda *_: None) if args.quiet else print
    cfg = options.config_from_args(_config_class(), args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.data == "simulate":
        cache = out / "transitions.npz"
        if cache.is_file():
            data = load_transitions(cache)
            say(f"train-proposal: {len(data)} cached transitions from {cache}")
        else:
            data = simulate_training_data(max_scoops=args.max_scoops, explore=args.explore,
                                          workers=args.workers, seed=args.seed,
                                          progress=options.progress(args))
            save_transitions(data, cache)
            say(f"train-proposal: simulated {len(data)} transitions -> {cache}")
    else:
        from wam.schemas.validate import check_store

        if not args.skip_checks:
            check_store(args.data, domain="minslope")
        data = ProposalData.from_store(args.data)
    model = train_proposal(data, train=cfg, device=args.device, progress=options.progress(args), log=say)
    model.meta["data"] = str(args.data)
    model.save(out)
    say(f"train-proposal: wrote {out}")
    return 0
