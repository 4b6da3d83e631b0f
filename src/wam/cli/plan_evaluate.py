"""``wam plan evaluate``: Table V, closed-loop depletion of the test piles by each policy."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "evaluate")
HELP = "run each policy's closed loop on the test configurations and write Table V, CSV and plots"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--policies",
        default="diffusion-direct,wam,geometric-heuristic,geometric-wm,sac",
        help="comma-separated policy names",
    )
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--out", required=True, help="output directory (resumes from its episodes.jsonl)")
    parser.add_argument("--proposal", default=None, help="proposal-model run (diffusion policies)")
    parser.add_argument("--world-model", default=None, help="world-model run (WM-ranked policies)")
    parser.add_argument("--sac", default=None, help="SAC run directory or .zip")
    parser.add_argument("--workers", type=int, default=None, help="episode processes (default: CPU count)")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--max-scoops", type=int, default=1600)
    parser.add_argument("--lookahead", default=None,
                        help="wam-lookahead options, e.g. depth=2,width=2,discount=0.9 (docs/planning.md)")
    parser.add_argument(
        "--time-budget",
        type=float,
        default=None,
        help="seconds; stop starting episodes after it (rerun to resume)",
    )


def run(args: argparse.Namespace) -> int:
    from wam.plan.evaluate import EvalSettings, evaluate
    from wam.plan.lookahead import LookaheadConfig

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    LookaheadConfig.parse(args.lookahead)  # a bad option fails here, before any episode runs
    settings = EvalSettings(
        proposal=args.proposal,
        world_model=args.world_model,
        sac=args.sac,
        device=args.device,
        episodes=args.episodes,
        max_scoops=args.max_scoops,
        lookahead=args.lookahead,
    )
    summary = evaluate(
        policies, out_dir=args.out, settings=settings, workers=args.workers, time_budget_s=args.time_budget
    )
    from pathlib import Path

    print((Path(args.out) / "table5.md").read_text())
    return 0 if summary["complete"] else 3
