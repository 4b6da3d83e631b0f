"""``wam models``: list the registered world models with parameter counts beside the paper's."""

from __future__ import annotations

import argparse
import json
import time

from wam.cli import options

COMMAND = "models"
HELP = "list the world-model architectures with their parameter counts and the paper's"
DESCRIPTION = (
    "List every registered world model: trained parameters (everything that receives gradients and runs "
    "at inference), the paper's count (Table IV), the relative difference, and the EMA target elements "
    "(Terrain-JEPA's target encoder: buffers without gradients, not counted). Optionally time the "
    "forward pass."
)

# The paper's Table IV order; models registered later follow alphabetically.
TABLE_ORDER = ("unet", "resunet", "dignet-s", "dignet-l", "terrain-jepa")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--in-channels", type=int, default=6, help="input channels (6: H, N, A)")
    parser.add_argument("--latency", action="store_true",
                        help="also time the median forward pass at batch 1 and 5 (model only, FP32)")
    options.add_roi(parser, help="ROI side in metres of the --latency input: 5 (25 cells), 10 (50 cells) or "
                    "60 (300 cells)")
    options.add_device(parser, help="device of --latency: auto (CUDA when available, else the CPU), cpu, "
                       "cuda or cuda:N")
    parser.add_argument("--repeats", type=int, default=20, help="timed forward passes per batch size")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of a table")


def _median_latency_ms(model, *, batch: int, cells: int, in_channels: int, device, repeats: int) -> float:
    import torch

    x = torch.randn(batch, in_channels, cells, cells, device=device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    times = []
    with torch.inference_mode():
        for i in range(repeats + 3):  # three warm-up passes
            sync()
            start = time.perf_counter()
            model(x)
            sync()
            if i >= 3:
                times.append(time.perf_counter() - start)
    times.sort()
    return 1e3 * times[len(times) // 2]


def run(args: argparse.Namespace) -> int:

    from wam.errors import InputError
    from wam.train.models import MODELS, build_model, count_parameters

    if args.in_channels < 1:
        raise InputError(f"--in-channels must be >= 1, got {args.in_channels}")
    if args.latency and args.repeats < 1:
        raise InputError(f"--repeats must be >= 1, got {args.repeats}")
    from wam.train.device import get_device

    cells = options.roi_cells(args.roi)
    names = [n for n in TABLE_ORDER if n in MODELS] + sorted(set(MODELS) - set(TABLE_ORDER))
    device = get_device(args.device)
    rows = []
    for name in names:
        model = build_model(name, in_channels=args.in_channels, seed=0).eval()
        count = count_parameters(model)
        paper = float(model.paper_params)
        row = {"name": name, "params": count.trained, "paper_params": paper,
               "relative_difference": count.trained / paper - 1.0, "ema_target": count.ema}
        if args.latency:
            model.to(device)
            for batch in (1, 5):
                row[f"batch{batch}_ms"] = _median_latency_ms(
                    model, batch=batch, cells=cells, in_channels=args.in_channels, device=device,
                    repeats=args.repeats)
        rows.append(row)
    if args.json:
        print(json.dumps({"in_channels": args.in_channels, "counted": "trained parameters",
                          "models": rows}, indent=2))
        return 0
    header = f"{'model':<14}{'params (M)':>12}{'paper (M)':>11}{'diff':>9}{'EMA target (M)':>16}"
    if args.latency:
        header += f"{'b1 (ms)':>10}{'b5 (ms)':>10}"
    print(header)
    for row in rows:
        ema = f"{row['ema_target'] / 1e6:.2f}" if row["ema_target"] else "-"
        line = (f"{row['name']:<14}{row['params'] / 1e6:>12.3f}{row['paper_params'] / 1e6:>11.2f}"
                f"{100 * row['relative_difference']:>+8.2f}%{ema:>16}")
        if args.latency:
            line += f"{row['batch1_ms']:>10.2f}{row['batch5_ms']:>10.2f}"
        print(line)
    print(f"counted: every trained parameter at {args.in_channels} input channels (all that receive "
          "gradients and run at inference); EMA target encoder buffers are listed apart, not counted")
    if args.latency:
        print(f"latency: median model-only FP32 forward on {device} at R={cells}")
    return 0
