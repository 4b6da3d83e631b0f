"""``wam bench plan``: per-decision time of a policy, split by stage, on a validation pile."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "plan")
HELP = "per-decision ms (proposal, admissibility, rasterisation, inference, selection) of a policy"
DESCRIPTION = (
    HELP + ". Without --proposal / --world-model, untrained models of the same architecture are timed "
    "(the network cost does not depend on the weights; the number of diffusion rounds may)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", default="wam", help="policy name (see `wam plan evaluate --help`)")
    parser.add_argument("--proposal", default=None, help="proposal-model run")
    parser.add_argument("--world-model", default=None, help="world-model run")
    parser.add_argument("--model", default="dignet-l", help="world-model architecture when no run is given")
    parser.add_argument("--decisions", type=options.count(1), default=30, help="timed decisions")
    parser.add_argument("--warmup", type=options.count(0), default=3,
                        help="untimed decisions before the timed ones")
    options.add_device(parser)
    parser.add_argument("--threads", type=options.count(1), default=None,
                        help="torch CPU threads (default: torch's)")
    parser.add_argument("--execute", action="store_true", help="execute each decision (terrain changes)")
    parser.add_argument("--lookahead", default=None, help="wam-lookahead options, e.g. expand_with=diffusion")
    parser.add_argument("--depths", default="2", help="wam-lookahead: comma-separated depths to time")
    parser.add_argument("--widths", default="2", help="wam-lookahead: comma-separated widths to time")


def _int_list(text: str, flag: str) -> list[int]:
    from wam.errors import InputError

    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError as err:
        raise InputError(f"{flag}: expected comma-separated integers, got {text!r}") from err


def run(args: argparse.Namespace) -> int:
    import dataclasses

    import numpy as np
    import torch

    from wam.datagen.minslope import MinSlopeEnv, validation_configurations
    from wam.plan.diffusion import DiffusionConfig, ProposalModel
    from wam.plan.lookahead import LookaheadConfig
    from wam.plan.policies import STAGES, make_policy
    from wam.train.checkpoint import WorldModel
    from wam.train.device import get_device

    if args.threads:
        torch.set_num_threads(args.threads)
    dev = get_device(args.device)
    proposal = (
        ProposalModel.load(args.proposal, device=str(dev))
        if args.proposal
        else ProposalModel(DiffusionConfig(), device=str(dev))
    )
    if args.world_model:
        wm = WorldModel.load(args.world_model, device=dev)
    else:
        from wam.datasets.torch_dataset import Normalization
        from wam.train.config import TrainConfig
        from wam.train.models import build_model

        wm = WorldModel(
            build_model(args.model, in_channels=6, seed=0),
            TrainConfig(model=args.model, roi_cells=50),
            Normalization((0.0,) * 6, (1.0,) * 6, 0.1, 6.0, 0.02),
            device=dev,
        )
    base = LookaheadConfig.parse(args.lookahead)
    grid = [(None, None)]
    if args.policy == "wam-lookahead":
        widths = _int_list(args.widths, "--widths")
        grid = [(d, w) for d in _int_list(args.depths, "--depths") for w in widths]
    pile, material, seed = validation_configurations(1)[0]
    for depth, width in grid:
        look = base if depth is None else dataclasses.replace(base, depth=depth, width=width)
        pol = make_policy(args.policy, proposal=proposal, world_model=wm, lookahead=look)
        env = MinSlopeEnv(pile, material, seed=seed)
        rows = {s: [] for s in STAGES}
        rounds = []
        for i in range(args.warmup + args.decisions):
            d = pol.decide(env, episode_seed=seed)
            if dev.type == "cuda":
                torch.cuda.synchronize()
            if i >= args.warmup:
                for s in STAGES:
                    rows[s].append(1e3 * d.timing.get(s, 0.0))
                if d.candidates is not None:
                    rounds.append(d.candidates.rounds)
            if args.execute:
                env.step(d.action)
        total = np.sum([rows[s] for s in STAGES], axis=0)
        parts = ", ".join(f"{s} {np.median(rows[s]):.2f}" for s in STAGES)
        label = args.policy + ("" if depth is None else f" depth {depth} width {width}")
        print(
            f"bench plan: {label} on {dev} ({torch.get_num_threads()} CPU threads), median of "
            f"{args.decisions} decisions [ms]: {parts}; total {np.median(total):.2f} "
            f"(mean {np.mean(total):.2f})"
            + (f"; diffusion rounds mean {np.mean(rounds):.2f}" if rounds else "")
        )
    return 0
