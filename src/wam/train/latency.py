"""Model-only forward latency, as the paper reports it: median FP32 time for a batch of 1 and of 5.

Inputs are a fixed random ``[B, C, R, R]`` tensor already on the device; each timed call is one
forward under ``torch.inference_mode``, synchronised on CUDA, after a warm-up. The forward is either
eager (``model(x)``) or, on CUDA, a replay of the forward captured in a CUDA graph (an input copy into
the graph's static buffer plus ``graph.replay()``, exactly what :class:`~wam.train.checkpoint.WorldModel`
does per planning step).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Sequence

import numpy as np
import torch

__all__ = ["device_name", "measure_latency", "measure_latency_modes"]


def device_name(device: torch.device | str) -> str:
    """A human name of the device (``"NVIDIA H100 80GB HBM3"``, ``"cpu (2 threads)"``)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({torch.get_num_threads()} threads)"


def _eager_context(device: torch.device, autocast: bool) -> contextlib.ExitStack:
    stack = contextlib.ExitStack()
    stack.enter_context(torch.inference_mode())
    stack.enter_context(torch.autocast(device.type, dtype=torch.bfloat16,
                                       enabled=autocast and device.type == "cuda"))
    return stack


def measure_latency(model: torch.nn.Module, *, in_channels: int, roi_cells: int,
                    device: torch.device | str = "cpu", batch_sizes: Sequence[int] = (1, 5),
                    warmup: int = 10, repeats: int = 50, channels_last: bool = False,
                    autocast: bool = False, cuda_graphs: bool = False, seed: int = 0) -> dict[int, float]:
    """Median forward time in milliseconds per batch size.

    Args:
        model: The network (put in eval mode here).
        in_channels: Input channels C.
        roi_cells: ROI side R.
        device: Where to run.
        batch_sizes: Batch sizes to time.
        warmup: Untimed calls first (cuDNN autotuning, caches, the graph capture).
        repeats: Timed calls; the median is reported.
        channels_last: NHWC inputs (off: on an H200 it was slower, 10.0 vs 9.35 ms at batch 5).
        autocast: bf16 autocast (the paper's figures are FP32: off).
        cuda_graphs: Time replays of a captured CUDA graph (CUDA only).
        seed: Seed of the random input.

    Raises:
        ValueError: ``cuda_graphs`` on a device that is not CUDA.
    """
    from wam.train.checkpoint import GraphedForward

    device = torch.device(device)
    cuda = device.type == "cuda"
    if cuda_graphs and not cuda:
        raise ValueError(f"CUDA graphs need a CUDA device, not {device}")
    model = model.to(device).eval()
    graphed = GraphedForward(model, autocast=autocast) if cuda_graphs else None
    gen = torch.Generator().manual_seed(seed)
    out: dict[int, float] = {}
    for b in batch_sizes:
        x = torch.randn((b, in_channels, roi_cells, roi_cells), generator=gen).to(device)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        times = []
        # The graph runner sets its own inference mode and autocast (without the weight cache).
        context = contextlib.nullcontext() if graphed is not None else _eager_context(device, autocast)
        with context:
            for k in range(warmup + repeats):
                if cuda:
                    torch.cuda.synchronize(device)
                t0 = time.perf_counter()
                if graphed is not None:
                    graphed(x)
                else:
                    model(x)
                if cuda:
                    torch.cuda.synchronize(device)
                if k >= warmup:
                    times.append(time.perf_counter() - t0)
        if graphed is not None and graphed.failure is not None:
            raise RuntimeError(f"CUDA graph capture failed: {graphed.failure}")
        out[int(b)] = float(np.median(times) * 1e3)
    return out


def measure_latency_modes(model: torch.nn.Module, *, in_channels: int, roi_cells: int,
                          device: torch.device | str = "cpu", batch_sizes: Sequence[int] = (1, 5),
                          warmup: int = 10, repeats: int = 50, autocast: bool = False, seed: int = 0,
                          ) -> dict[str, dict[int, float] | str]:
    """Eager and CUDA-graph latencies side by side: ``{"eager": {b: ms}, "graph": {b: ms} or why not}``.

    On the CPU, or where the capture fails, ``"graph"`` holds the reason as a string.
    """
    kw = dict(in_channels=in_channels, roi_cells=roi_cells, device=device, batch_sizes=batch_sizes,
              warmup=warmup, repeats=repeats, autocast=autocast, seed=seed)
    result: dict[str, dict[int, float] | str] = {"eager": measure_latency(model, **kw)}
    if torch.device(device).type != "cuda":
        result["graph"] = "n/a (CUDA graphs need a CUDA device)"
        return result
    try:
        result["graph"] = measure_latency(model, cuda_graphs=True, **kw)
    except RuntimeError as err:
        result["graph"] = f"n/a ({err})"
    return result
