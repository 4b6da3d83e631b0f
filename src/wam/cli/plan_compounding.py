"""``wam plan compounding``: predicted vs simulated terrain after 1, 2, 3 scoops on validation piles."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("plan", "compounding")
HELP = "compounding error of a world model's predicted terrain over 1..H scoops (validation piles)"
DESCRIPTION = (
    HELP + ". From several decisions of each validation episode, the Geometric-5 heuristic digs H scoops; "
    "the world model predicts the same actions in a chain, each planned on its own predicted terrain "
    "(as wam-lookahead does). Prints the MAE of the terrain change on the changed cells, the IoU of the "
    "changed cells and the load error per scoop count; --out writes the rows as JSON."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world-model", required=True, help="world-model run")
    parser.add_argument("--episodes", type=int, default=4, help="validation episodes")
    parser.add_argument("--horizon", type=int, default=3, help="scoops per window")
    parser.add_argument("--starts", type=int, default=4, help="windows per episode")
    parser.add_argument("--spacing", type=int, default=3, help="scoops dug between windows")
    parser.add_argument("--change-threshold", type=float, default=0.02, help="changed cell: |dh| above [m]")
    options.add_device(parser)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--out", default=None, help="JSON file for the per-window rows and the table")


def run(args: argparse.Namespace) -> int:
    import json
    from pathlib import Path

    import torch

    from wam.datagen.minslope import MinSlopeEnv, validation_configurations
    from wam.errors import InputError
    from wam.plan.lookahead import compounding_error, compounding_table
    from wam.train.checkpoint import WorldModel

    for flag, v in (("--episodes", args.episodes), ("--horizon", args.horizon), ("--starts", args.starts)):
        if v < 1:
            raise InputError(f"{flag} must be at least 1, got {v}")
    if args.spacing < 0 or not args.change_threshold > 0:
        raise InputError("--spacing must be >= 0 and --change-threshold positive")
    if args.threads:
        torch.set_num_threads(args.threads)
    wm = WorldModel.load(args.world_model, device=args.device)
    rows = []
    for e, (pile, material, seed) in enumerate(validation_configurations(args.episodes)):
        env = MinSlopeEnv(pile, material, seed=seed)
        for r in compounding_error(env, wm, episode_seed=seed, horizon=args.horizon, starts=args.starts,
                                   spacing=args.spacing, change_threshold_m=args.change_threshold):
            rows.append({"episode": e, **r})
    table = compounding_table(rows)
    print(f"compounding error of {args.world_model} on {args.episodes} validation episodes "
          f"({args.starts} windows of {args.horizon} scoops each, changed cells |dh| > "
          f"{100 * args.change_threshold:.0f} cm)")
    print("| scoops | windows | change MAE (mm) | no-change MAE (mm) | changed-cell IoU | load MAE (m^3) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for t in table:
        print(f"| {t['scoops']} | {t['windows']} | {1e3 * t['mae_m']:.1f} | "
              f"{1e3 * t['no_change_mae_m']:.1f} | {t['iou']:.3f} | {t['load_mae_m3']:.2f} |")
    if args.out:
        Path(args.out).write_text(json.dumps({"rows": rows, "table": table}, indent=1))
    return 0
