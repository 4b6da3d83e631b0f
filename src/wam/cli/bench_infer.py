"""``wam bench infer``: median batch-1 and batch-5 forward latency of a world model, eager and graphed,
or exported and run by onnxruntime or TensorRT (``--backend``)."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "HELP", "add_arguments", "run"]

COMMAND = ("bench", "infer")
HELP = "median batch-1 / batch-5 forward latency (ms) of a model or a trained run, eager and CUDA graph"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--model", default="dignet-l", help="architecture (ignored with --run)")
    parser.add_argument("--run", default=None, help="a trained run folder to time instead")
    parser.add_argument("--device", default="auto")
    parser.add_argument("--roi", type=int, default=50, help="ROI side in cells")
    parser.add_argument("--repeats", type=int, default=200)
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
    from wam.train.checkpoint import load_checkpoint, resolve_device
    from wam.train.latency import device_name, measure_latency_modes

    dev = resolve_device(args.device)
    if args.run:
        model, config, _ = load_checkpoint(args.run, device=dev)
        name, channels, roi = config.model, len(channel_indices(config.inputs)), config.roi_cells or args.roi
    else:
        from wam.train.models import build_model

        model, name, channels, roi = build_model(args.model), args.model, 6, args.roi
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
