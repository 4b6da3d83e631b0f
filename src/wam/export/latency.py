"""Forward latency of an exported world model, per backend: onnxruntime (CPU or CUDA) and TensorRT.

The same protocol as :func:`wam.train.latency.measure_latency`: a fixed random ``[B, C, R, R]`` input,
warm-up calls, then the median of the timed ones, per batch size. onnxruntime is timed on host arrays
(its CPU provider, or the CUDA provider with its copies in and out, as a planner would call it);
TensorRT on device tensors, synchronised, like the torch figures.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from wam.errors import InputError
from wam.export.runs import (
    WORLD_MODEL_ONNX,
    TensorRTForward,
    build_tensorrt_engine,
    export_onnx_graph,
    tensorrt_missing,
)

__all__ = ["BACKENDS", "exported_latency"]

BACKENDS = ("torch", "onnxruntime", "tensorrt")


def _median_ms(call, *, warmup: int, repeats: int, sync=None) -> float:
    times = []
    for k in range(warmup + repeats):
        t0 = time.perf_counter()
        call()
        if sync is not None:
            sync()
        if k >= warmup:
            times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def exported_latency(model: torch.nn.Module, *, backend: str, in_channels: int, roi_cells: int,
                     device: str = "cpu", batch_sizes: Sequence[int] = (1, 5), warmup: int = 10,
                     repeats: int = 50, fp16: bool = False, seed: int = 0) -> dict[int, float]:
    """Median forward milliseconds per batch size of ``model`` exported to ONNX and run by ``backend``
    (``"onnxruntime"`` on ``device``'s provider, or ``"tensorrt"``, FP32 or ``fp16``).

    Raises:
        InputError: An unknown backend, or one this machine lacks (the message says what is missing).
    """
    if backend not in ("onnxruntime", "tensorrt"):
        raise InputError(f"unknown exported backend {backend!r}: onnxruntime or tensorrt")
    if backend == "tensorrt" and tensorrt_missing():
        raise InputError(f"--backend tensorrt needs {tensorrt_missing()}")
    model = model.to("cpu").eval()
    gen = torch.Generator().manual_seed(seed)
    xs = {b: torch.randn((b, in_channels, roi_cells, roi_cells), generator=gen) for b in batch_sizes}
    out: dict[int, float] = {}
    with tempfile.TemporaryDirectory(prefix="wam-export-") as tmp:
        path = Path(tmp) / WORLD_MODEL_ONNX
        export_onnx_graph(model, (xs[batch_sizes[0]],), path, inputs=["x"], outputs=["delta_h_n", "volume_n"],
                     opset=17)
        if backend == "onnxruntime":
            import onnxruntime as ort

            cuda = str(device).startswith("cuda")
            providers = ["CUDAExecutionProvider"] * cuda + ["CPUExecutionProvider"]
            if cuda and "CUDAExecutionProvider" not in ort.get_available_providers():
                raise InputError("--backend onnxruntime on cuda needs onnxruntime-gpu "
                                 "(this onnxruntime has no CUDA provider)")
            opts = ort.SessionOptions()
            opts.intra_op_num_threads = max(1, torch.get_num_threads())
            session = ort.InferenceSession(str(path), opts, providers=providers)
            for b, x in xs.items():
                feed = {"x": x.numpy()}
                out[int(b)] = _median_ms(lambda feed=feed: session.run(None, feed), warmup=warmup,
                                         repeats=repeats)
            return out
        inputs = {"x": ["batch", in_channels, roi_cells, roi_cells]}
        engine = TensorRTForward(build_tensorrt_engine(path, inputs, fp16=fp16, max_batch=max(batch_sizes)))
        for b, x in xs.items():
            xd = x.to("cuda")
            out[int(b)] = _median_ms(lambda xd=xd: engine(x=xd), warmup=warmup, repeats=repeats,
                                     sync=torch.cuda.synchronize)
    return out
