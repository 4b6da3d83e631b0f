"""``wam export``: a trained run as a deployment artefact (ONNX graph, TensorRT engine), checked against
torch on real samples, or a sample store as an HDF5 file or a Hugging Face dataset folder."""

from __future__ import annotations

import argparse

from wam.cli import options

__all__ = ["COMMAND", "DESCRIPTION", "HELP", "add_arguments", "run"]

COMMAND = "export"
HELP = "export a trained run as ONNX (or a TensorRT engine), or a store as HDF5 or a Hugging Face dataset"
DESCRIPTION = (
    "Export PATH to --out. What PATH is decides the formats: a world-model run (wam train) or a "
    "proposal-model run (wam plan train-proposal) exports as onnx (opset 17, dynamic batch, checked "
    "against torch's fp32 forward on real samples with onnxruntime) or tensorrt (the ONNX export plus an "
    "engine; needs the tensorrt wheel and a CUDA GPU). A world-model export folder is itself a world "
    "model: wam plan evaluate --world-model EXPORT_DIR runs it with onnxruntime. A sample store exports "
    "as hdf5 (one .h5 file) or hf (parquet shards and a dataset card); wam import hdf5|hf reads them back."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("path", help="a run folder or a sample store")
    parser.add_argument("--format", required=True, dest="fmt",
                        help="onnx or tensorrt for runs; hf or hdf5 for stores")
    parser.add_argument("--out", required=True,
                        help="export folder (replaced if it holds an export), or the .h5 file of hdf5")
    runs = parser.add_argument_group("run exports (--format onnx|tensorrt)")
    runs.add_argument("--store", default=None,
                      help="store whose samples check a world-model export (default: the run's store)")
    runs.add_argument("--samples", type=options.count(1), default=64, help="real samples the check compares")
    runs.add_argument("--opset", type=options.count(7), default=17, help="ONNX opset")
    runs.add_argument("--fp16", action="store_true", help="TensorRT: an FP16 engine (default FP32)")
    runs.add_argument("--max-batch", type=options.count(1), default=64,
                      help="TensorRT: largest batch of the engine")
    stores = parser.add_argument_group("store exports (--format hf|hdf5)")
    stores.add_argument("--licence", "--license", dest="licence", default=None,
                        help="hf: dataset-card licence id such as cc-by-4.0 (default: the store "
                        "provenance's, else 'unknown')")
    stores.add_argument("--push", metavar="REPO", default=None,
                        help="hf: also upload the folder to this Hub dataset repository (needs HF_TOKEN "
                        "or `huggingface-cli login`)")
    stores.add_argument("--shard-mb", type=options.positive, default=256.0,
                        help="hf: uncompressed megabytes of samples per parquet shard")
    stores.add_argument("--overwrite", action="store_true", help="hf, hdf5: replace an existing output")


def run(args: argparse.Namespace) -> int:
    from wam.export import export, path_kind

    if path_kind(args.path) == "store":
        opts = {"overwrite": args.overwrite, "push": args.push}
        if args.fmt == "hf":
            opts.update(licence=args.licence, shard_mb=args.shard_mb)
        manifest = export(args.path, fmt=args.fmt, out=args.out, **opts)
        what = "HDF5" if manifest["format"] == "hdf5" else "parquet shards + dataset card"
        print(f"{manifest['out']}: {manifest['samples']} samples, {manifest['episodes']} episodes ({what})")
        if "pushed" in manifest:
            print(f"pushed to {manifest['pushed']}")
        return 0
    opts = {"store": args.store, "samples": args.samples, "opset": args.opset}
    if args.fmt == "tensorrt":
        opts.update(fp16=args.fp16, max_batch=args.max_batch)
    manifest = export(args.path, fmt=args.fmt, out=args.out, **opts)
    check = manifest.get("check", {})
    errs = ", ".join(f"{k.removeprefix('max_abs_err_')} {v:.2g}" for k, v in check.items()
                     if k.startswith("max_abs_err_"))
    print(f"exported {manifest['kind']} {args.path} as {manifest['format']} (opset {manifest['opset']}, "
          f"dynamic batch) to {args.out}: onnxruntime vs torch on {check.get('samples')} real samples, "
          f"max |error| {errs} (tolerance {check.get('atol'):g} + {check.get('rtol'):g} |torch|)")
    return 0
