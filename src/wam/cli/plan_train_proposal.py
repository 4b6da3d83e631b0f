"""``wam plan train-proposal``: train the conditional DDPM that proposes scoop actions."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "train-proposal")
HELP = "train the diffusion proposal model (coverage pretraining, then productive fine-tuning)"
DESCRIPTION = (
    "Train the conditional DDPM over the 7-D action on the MinSlope training split. --data is a Global-60 "
    "sample store (world-fixed workspace heights) or 'simulate' to roll behaviour episodes on the 24 x 4 "
    "training configurations (cached as RUN/transitions.npz, so a rerun skips the simulation)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", required=True, help="Global-60 STORE, or 'simulate'")
    parser.add_argument("--out", required=True, help="run directory to write")
    parser.add_argument("--coverage-steps", type=int, default=20_000)
    parser.add_argument("--finetune-steps", type=int, default=5_000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--lr", type=float, default=1e-3)
    parser.add_argument("--boost", type=float, default=1.6, help="fine-tuning factor per stratum (boost**s)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--workers", type=int, default=None, help="processes simulating behaviour episodes")
    parser.add_argument("--max-scoops", type=int, default=1600, help="scoop limit of a behaviour episode")
    parser.add_argument(
        "--explore", type=float, default=0.3, help="share of uniform random admissible actions"
    )
    parser.add_argument("--skip-checks", action="store_true", help="use a store its checks refuse")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from wam.plan.diffusion import ProposalData, TrainConfig, train_proposal
    from wam.plan.proposal_data import load_transitions, save_transitions, simulate_training_data

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.data == "simulate":
        cache = out / "transitions.npz"
        if cache.is_file():
            data = load_transitions(cache)
            print(f"train-proposal: {len(data)} cached transitions from {cache}")
        else:
            data = simulate_training_data(
                max_scoops=args.max_scoops,
                explore=args.explore,
                workers=args.workers,
                seed=args.seed,
                progress=None,
            )
            save_transitions(data, cache)
            print(f"train-proposal: simulated {len(data)} transitions -> {cache}")
    else:
        from wam.schemas.validate import check_store

        if not args.skip_checks:
            check_store(args.data, domain="minslope")
        data = ProposalData.from_store(args.data)
    cfg = TrainConfig(
        coverage_steps=args.coverage_steps,
        finetune_steps=args.finetune_steps,
        batch_size=args.batch_size,
        lr=args.lr,
        boost=args.boost,
        seed=args.seed,
    )
    model = train_proposal(data, train=cfg, device=args.device, progress=None, log=print)
    model.meta["data"] = str(args.data)
    model.save(out)
    print(f"train-proposal: wrote {out}")
    return 0
