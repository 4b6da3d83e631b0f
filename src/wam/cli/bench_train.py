"""``wam bench train``: training throughput (samples/s) of a world model with data resident on the device."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "train")
HELP = "training samples/s of a model (bf16, channels-last, data on the device)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="dignet-l")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--roi", type=int, default=50, help="ROI side in cells (25, 50, 300)")
    parser.add_argument("--steps", type=int, default=200, help="timed optimizer steps")
    parser.add_argument("--warmup", type=int, default=30)
    parser.add_argument("--compile", action="store_true")
    parser.add_argument("--compile-mode", default="default")
    parser.add_argument("--fp32", action="store_true", help="no bf16 autocast")


def run(args: argparse.Namespace) -> int:
    from wam.train.checkpoint import resolve_device
    from wam.train.latency import device_name
    from wam.train.trainer import training_throughput

    r = training_throughput(args.model, device=args.device, batch_size=args.batch_size, roi_cells=args.roi,
                            steps=args.steps, warmup=args.warmup, compile=args.compile,
                            compile_mode=args.compile_mode, amp=not args.fp32)
    dev = resolve_device(args.device)
    print(f"{args.model} train on {device_name(dev)}: {r['samples_per_s']:.0f} samples/s "
          f"(batch {args.batch_size}, ROI {args.roi}, {r['step_ms']:.2f} ms/step, "
          f"{'fp32' if args.fp32 or dev.type != 'cuda' else 'bf16'}, warm-up {r['warmup_s']:.1f} s)")
    return 0
