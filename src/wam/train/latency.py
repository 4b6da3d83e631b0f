"""Model-only forward latency, as the paper reports it: median FP32 time for a batch of 1 and of 5.

Inputs are a fixed random ``[B, C, R, R]`` tensor already on the device; each timed call is one
``model(x)`` under ``torch.inference_mode``, synchronised on CUDA, after a warm-up.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import torch

__all__ = ["device_name", "measure_latency"]


def device_name(device: torch.device | str) -> str:
    """A human name of the device (``"NVIDIA H100 80GB HBM3"``, ``"cpu (2 threads)"``)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({torch.get_num_threads()} threads)"


def measure_latency(model: torch.nn.Module, *, in_channels: int, roi_cells: int,
                    device: torch.device | str = "cpu", batch_sizes: Sequence[int] = (1, 5),
                    warmup: int = 10, repeats: int = 50, channels_last: bool | None = None,
                    autocast: bool = False, seed: int = 0) -> dict[int, float]:
    """Median forward time in milliseconds per batch size.

    Args:
        model: The network (put in eval mode here).
        in_channels: Input channels C.
        roi_cells: ROI side R.
        device: Where to run.
        batch_sizes: Batch sizes to time.
        warmup: Untimed calls first (cuDNN autotuning, caches).
        repeats: Timed calls; the median is reported.
        channels_last: NHWC inputs; default on CUDA.
        autocast: bf16 autocast (the paper's figures are FP32: off).
        seed: Seed of the random input.
    """
    device = torch.device(device)
    model = model.to(device).eval()
    if channels_last is None:
        channels_last = device.type == "cuda"
    gen = torch.Generator().manual_seed(seed)
    out: dict[int, float] = {}
    for b in batch_sizes:
        x = torch.randn((b, in_channels, roi_cells, roi_cells), generator=gen).to(device)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        times = []
        with torch.inference_mode(), torch.autocast(device.type, dtype=torch.bfloat16,
                                                    enabled=autocast and device.type == "cuda"):
            for k in range(warmup + repeats):
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                t0 = time.perf_counter()
                model(x)
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                if k >= warmup:
                    times.append(time.perf_counter() - t0)
        out[int(b)] = float(np.median(times) * 1e3)
    return out
