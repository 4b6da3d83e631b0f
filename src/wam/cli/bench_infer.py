"""``wam bench infer``: median batch-1 and batch-5 forward latency of a world model, eager and graphed,
or exported and run by onnxruntime or TensorRT (``--backend``)."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "infer")
HELP = "median batch-1 / batch-5 forward latency (ms) of a model or a trained run, eager and CUDA graph"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="dignet-l", help="architecture (ignored with --run)")
    parser.add_argument("--run", default=None, help="a trained run folder to time instead")
    options.add_device(parser)
    options.add_roi(parser, help="ROI side in metres of the input: 5 (25 cells), 10 (50 cells) or 60 "
                    "(300 cells); a run's own ROI with --run")
    parser.add_argument("--repeats", type=options.count(1), default=200,
                        help="timed forward passes per batch size")
    parser.add_argument("--bf16", action="store_true", help="bf16 autocast (the paper's figures are FP32)")
    parser.add_argument("--backend", default="torch", choices=("torch", "onnxruntime", "tensorrt"),
                        help="torch (eager and CUDA graph), or the model exported to ONNX and run by "
                             "onnxruntime or TensorRT (--bf16 there: an FP16 engine)")


def _fmt(lat) -> str:
    if isinstance(lat, str):
        return lat
    return ", ".join(f"batch-{b} {ms:.3f} ms" for b, ms in lat.items())


def run(args: argparse.Namespace) -> int:
    from wam.datasets.torch_dataset import channel_indices
    from wam.train.checkpoint import load_checkpoint
    from wam.train.device import get_device
    from wam.train.latency import device_name, measure_latency_modes

    dev = get_device(args.device)
    cells = options.roi_cells(args.roi)
    if args.run:
        model, config, _ = load_checkpoint(args.run, device=dev)
        name, channels, roi = config.model, len(channel_indices(config.inputs)), config.roi_cells or cells
    else:
        from wam.train.models import build_model

        model, name, channels, roi = build_model(args.model), args.model, 6, cells
    if args.backend != "torch":
        from wam.export.latency import exported_latency

        lat = exported_latency(model, backend=args.backend, in_channels=channels, roi_cells=roi,
                               device=str(dev), repeats=args.repeats, fp16=args.bf16)
        precision = ("fp16" if args.bf16 else "fp32") if args.backend == "tensorrt" else "fp32"
        print(f"{name} infer on {device_name(dev)}, {args.backend} ({precision}, ROI {roi}, "
              f"median of {args.repeats}):")
        print(f"  {args.backend}: {_fmt(lat)}")
        return 0
    lat = measure_latency_modes(model, in_channels=channels, roi_cells=roi, device=dev, repeats=args.repeats,
                                autocast=args.bf16)
    print(f"{name} infer on {device_name(dev)} ({'bf16' if args.bf16 else 'fp32'}, ROI {roi}, "
          f"median of {args.repeats}):")
    print(f"  eager: {_fmt(lat['eager'])}")
    print(f"  graph: {_fmt(lat['graph'])}")
    return 0
