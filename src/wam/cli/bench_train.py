"""``wam bench train``: training throughput (samples/s) of a world model with data resident on the device,
eager and with the whole step in a CUDA graph."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "train")
HELP = "training samples/s of a model (bf16, data on the device), eager and CUDA graph"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="dignet-l", help="architecture name (see `wam models`)")
    options.add_device(parser)
    parser.add_argument("--batch-size", type=options.count(1), default=32, help="samples per optimizer step")
    options.add_roi(parser)
    parser.add_argument("--steps", type=options.count(1), default=200, help="timed optimizer steps")
    parser.add_argument("--warmup", type=options.count(0), default=30,
                        help="untimed steps before the timed ones")
    parser.add_argument("--mode", choices=("both", "eager", "graph"), default="both",
                        help="time the eager step, the CUDA-graph step, or both")
    parser.add_argument("--channels-last", action="store_true", help="NHWC (measured slower on an H200)")
    parser.add_argument("--compile", action="store_true", help="torch.compile (eager mode only)")
    parser.add_argument("--compile-mode", default="default", help="torch.compile mode")
    parser.add_argument("--fp32", action="store_true", help="no bf16 autocast")
    options.add_seed(parser, help="seed of the model's weights and the random samples")


def run(args: argparse.Namespace) -> int:
    from wam.train.device import get_device
    from wam.train.latency import device_name
    from wam.train.trainer import training_throughput

    dev = get_device(args.device)
    cells = options.roi_cells(args.roi)
    precision = "fp32" if args.fp32 or dev.type != "cuda" else "bf16"
    print(f"{args.model} train on {device_name(dev)} (batch {args.batch_size}, ROI {args.roi} m, {precision}"
          f"{', channels-last' if args.channels_last else ''}, {args.steps} steps):")
    for mode in ("eager", "graph"):
        if args.mode not in ("both", mode):
            continue
        if mode == "graph" and dev.type != "cuda":
            print("  graph: n/a (CUDA graphs need a CUDA device)")
            continue
        r = training_throughput(args.model, device=str(dev), batch_size=args.batch_size, roi_cells=cells,
                                seed=args.seed,
                                steps=args.steps, warmup=args.warmup, amp=not args.fp32,
                                channels_last=args.channels_last, cuda_graphs=mode == "graph",
                                compile=args.compile and mode == "eager", compile_mode=args.compile_mode)
        if mode == "graph" and not r["cuda_graphs"]:
            print(f"  graph: n/a (capture failed, ran eagerly: {r['graph_failure']})")
            continue
        print(f"  {mode}: {r['samples_per_s']:.0f} samples/s ({r['step_ms']:.2f} ms/step, "
              f"warm-up {r['warmup_s']:.1f} s)")
    return 0
