"""``wam plan evaluate``: Table V, closed-loop depletion of the test piles by each policy.

Its flags are the fields of :class:`wam.plan.evaluate.EvalSettings` (see :mod:`wam.cli.options`).
"""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "evaluate")
HELP = "run each policy's closed loop on the test configurations and write Table V, CSV and plots"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from wam.plan.evaluate import EvalSettings

    parser.add_argument(
        "--policies",
        default="diffusion-direct,wam,geometric-heuristic,geometric-wm,sac",
        help="comma-separated policy names",
    )
    parser.add_argument("--out", required=True, help="output directory (resumes from its episodes.jsonl)")
    options.add_config(parser, EvalSettings,
                       types={"episodes": options.count(1), "max_scoops": options.count(1),
                              "residual_threshold": options.fraction})
    parser.add_argument("--workers", type=options.count(1), default=None,
                        help="episode processes (default: the CPU count)")
    options.add_time_budget(parser, help="wall seconds after which no new episode starts (rerun to resume)")
    options.add_progress(parser, quiet_help="print nothing but errors (Table V is still written)")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from wam.plan.evaluate import EvalSettings, evaluate
    from wam.plan.lookahead import LookaheadConfig

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    settings = options.config_from_args(EvalSettings, args)
    LookaheadConfig.parse(settings.lookahead)  # a bad option fails here, before any episode runs
    summary = evaluate(policies, out_dir=args.out, settings=settings, workers=args.workers,
                       time_budget_s=args.time_budget_s, progress=options.progress(args),
                       log=(lambda *_: None) if args.quiet else print)
    if not args.quiet:
        print((Path(args.out) / "table5.md").read_text())
    return 0 if summary["complete"] else 3
