"""``wam demo``: the end-to-end job on small embedded defaults.

Generates a small MinSlope store, validates it, trains a small world model, evaluates it, trains a
small diffusion proposal model, runs short closed loops of WAM and two baselines on test piles, and
prints the tables. Every step is the real ``wam`` subcommand a user would run, in order, so the demo
doubles as a tour of the command line (each step prints the command it runs).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from wam.cli import options
from wam.errors import WamError

__all__ = ["COMMAND", "DEMO_SIZES", "HELP", "add_arguments", "demo_steps", "run"]

COMMAND = "demo"
HELP = "end-to-end run on small defaults: generate, validate, train, evaluate, plan, tables"
DESCRIPTION = (
    "Run wam end to end on small embedded defaults, in minutes on a laptop CPU: generate a MinSlope "
    "store, validate it, train and evaluate a world model, train a diffusion proposal model, run short "
    "closed loops (WAM, diffusion-direct, geometric-heuristic) on test piles, and print the tables. "
    "Re-running with the same --out resumes finished steps."
)


@dataclass(frozen=True)
class DemoSize:
    """How big each step of the demo is."""

    episodes: int
    max_scoops: int
    model: str
    epochs: int
    proposal_scoops: int
    coverage_steps: int
    finetune_steps: int
    proposal_batch: int
    plan_episodes: int
    plan_scoops: int


DEMO_SIZES = {
    # About 100 s on the 2-core CI machine.
    "default": DemoSize(episodes=10, max_scoops=60, model="dignet-s", epochs=6, proposal_scoops=25,
                        coverage_steps=500, finetune_steps=100, proposal_batch=64, plan_episodes=2,
                        plan_scoops=30),
    # A smoke run of the same pipeline (tests, CI).
    "tiny": DemoSize(episodes=4, max_scoops=20, model="unet", epochs=2, proposal_scoops=8,
                     coverage_steps=40, finetune_steps=10, proposal_batch=32, plan_episodes=1, plan_scoops=6),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="wam-demo", help="folder for the store, runs and tables")
    parser.add_argument("--size", default="default", choices=sorted(DEMO_SIZES), help="how big the run is")
    parser.add_argument("--workers", type=options.count(1), default=None,
                        help="simulation processes (default: the CPU count)")
    options.add_device(parser)
    options.add_seed(parser)


def demo_steps(out: Path, *, size: DemoSize, workers: int, device: str, seed: int) -> list[tuple[str, list]]:
    """The demo as a list of (title, wam argv) steps."""
    store = out / "minslope.zarr"
    run = out / "runs" / size.model
    proposal = out / "proposal"
    tables = out / "tables"
    w = str(workers)
    return [
        ("generate a MinSlope store",
         ["generate", "minslope", "--out", store, "--episodes", size.episodes, "--max-scoops",
          size.max_scoops, "--workers", w, "--seed", seed]),
        ("validate it", ["validate", store]),
        ("look at it", ["inspect", store, "--png", out / "samples.png", "--samples", 4]),
        (f"train a {size.model} world model",
         ["train", "--data", store, "--model", size.model, "--out", run, "--epochs", size.epochs,
          "--device", device, "--seed", seed]),
        ("evaluate it on the test split", ["evaluate", run, "--data", store, "--split", "test",
                                           "--device", device]),
        ("train a diffusion proposal model",
         ["plan", "train-proposal", "--data", "simulate", "--out", proposal, "--max-scoops",
          size.proposal_scoops, "--coverage-steps", size.coverage_steps, "--finetune-steps",
          size.finetune_steps, "--batch-size", size.proposal_batch, "--workers", w, "--device", device,
          "--seed", seed]),
        ("closed loops on test piles",
         ["plan", "evaluate", "--policies", "wam,diffusion-direct,geometric-heuristic", "--episodes",
          size.plan_episodes, "--max-scoops", size.plan_scoops, "--proposal", proposal, "--world-model",
          run, "--out", out / "plan", "--workers", 1, "--device", device]),
        ("architecture table", ["table", run, "--kind", "arch", "--out", tables, "--split", "test"]),
        ("cross-domain table", ["table", run, "--kind", "cross-domain", "--out", tables]),
    ]


def run(args: argparse.Namespace) -> int:
    from wam.cli.main import main as wam_main

    size = DEMO_SIZES[args.size]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    workers = args.workers or min(os.cpu_count() or 1, 4)
    steps = demo_steps(out, size=size, workers=workers, device=args.device, seed=args.seed)
    t0 = time.perf_counter()
    for k, (title, argv) in enumerate(steps, 1):
        argv = [str(a) for a in argv]
        print(f"\n== [{k}/{len(steps)}] {title}\n$ wam {shlex.join(argv)}", flush=True)
        t = time.perf_counter()
        rc = wam_main(argv)
        # `plan evaluate` exits 3 when episodes hit the demo's short scoop limit: that is expected here.
        if rc not in (0, 3):
            raise WamError(f"demo step {k} ({title}) failed with exit status {rc}")
        print(f"   ({time.perf_counter() - t:.1f} s)", flush=True)
    print(f"\n== wam demo finished in {time.perf_counter() - t0:.0f} s; everything is in {out}/", flush=True)
    # The closed loops are too short to reach the 10 % threshold, so the demo shows the policies after
    # equal scoop counts (plan/progress.md), not Table V's success and N10.
    tables = (out / "tables" / "arch.md", out / "tables" / "cross_domain.md", out / "plan" / "progress.md")
    for path in tables:
        if path.is_file():
            print(f"\n{path}:\n{path.read_text()}")
    sys.stdout.flush()
    return 0
