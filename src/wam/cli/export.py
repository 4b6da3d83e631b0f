"""``wam export``: a trained run as a deployment artefact (ONNX graph, TensorRT engine), checked against
torch on real samples."""

from __future__ import annotations

import argparse

__all__ = ["COMMAND", "DESCRIPTION", "HELP", "add_arguments", "run"]

COMMAND = "export"
HELP = "export a trained world-model or proposal run as ONNX (or a TensorRT engine)"
DESCRIPTION = (
    "Export PATH into the folder --out. What PATH is decides the formats: a world-model run (wam train) "
    "or a proposal-model run (wam plan train-proposal) exports as onnx (opset 17, dynamic batch, checked "
    "against torch's fp32 forward on real samples with onnxruntime) or tensorrt (the ONNX export plus an "
    "engine; needs the tensorrt wheel and a CUDA GPU). A world-model export folder is itself a world "
    "model: wam plan evaluate --world-model EXPORT_DIR runs it with onnxruntime."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="a run folder (or another exportable path)")
    parser.add_argument("--format", required=True, dest="fmt", help="onnx or tensorrt for runs")
    parser.add_argument("--out", required=True, help="export folder (replaced if it holds an export)")
    parser.add_argument("--store", default=None,
                        help="store whose samples check a world-model export (default: the run's store)")
    parser.add_argument("--samples", type=int, default=64, help="real samples the check compares")
    parser.add_argument("--opset", type=int, default=17, help="ONNX opset")
    parser.add_argument("--fp16", action="store_true", help="TensorRT: an FP16 engine (default FP32)")
    parser.add_argument("--max-batch", type=int, default=64, help="TensorRT: largest batch of the engine")


def run(args: argparse.Namespace) -> int:
    from wam.export import export

    options = {"store": args.store, "samples": args.samples, "opset": args.opset}
    if args.fmt == "tensorrt":
        options.update(fp16=args.fp16, max_batch=args.max_batch)
    manifest = export(args.path, fmt=args.fmt, out=args.out, **options)
    check = manifest.get("check", {})
    errs = ", ".join(f"{k.removeprefix('max_abs_err_')} {v:.2g}" for k, v in check.items()
                     if k.startswith("max_abs_err_"))
    print(f"exported {manifest['kind']} {args.path} as {manifest['format']} (opset {manifest['opset']}, "
          f"dynamic batch) to {args.out}: onnxruntime vs torch on {check.get('samples')} real samples, "
          f"max |error| {errs} (tolerance {check.get('atol'):g} + {check.get('rtol'):g} |torch|)")
    return 0
