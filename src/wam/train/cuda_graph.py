"""CUDA-graph capture and replay, written once for the trainer, the world model and the proposal sampler.

The recipe (PyTorch's "CUDA Graphs" notes): warm the function up on a side stream (cuDNN autotuning,
lazy initialisation and the allocator must not act during capture), copy example inputs into static
tensors, capture the function on them, then per call copy the new inputs into the static tensors and
replay. The outputs are the graph's static tensors: the next replay overwrites them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Sequence
from typing import Any

import torch

__all__ = ["StaticGraph", "on_side_stream"]


def on_side_stream(fn: Callable[[], Any], device: torch.device) -> Any:
    """``fn()`` on a fresh side stream of ``device``; the current stream waits for it."""
    side = torch.cuda.Stream(device)
    side.wait_stream(torch.cuda.current_stream(device))
    with torch.cuda.stream(side):
        out = fn()
    torch.cuda.current_stream(device).wait_stream(side)
    return out


class StaticGraph:
    """``fn(*inputs)`` captured once on static copies of ``examples``; calling it copies and replays.

    Args:
        fn: The function to capture (tensors in, a tensor or a tuple of tensors out).
        examples: Example inputs on one CUDA device; their shapes, dtypes and layouts are fixed.
        warmup: Eager calls of ``fn`` on the static inputs, on a side stream, before the capture.
        pool: A graph memory pool (``torch.cuda.graph_pool_handle()``) shared with other graphs.
        context: Returns the context entered around warm-up and capture (inference mode, autocast).
        before_capture: Called right before the capture (e.g. ``opt.zero_grad(set_to_none=True)``,
            so that gradients are allocated in the graph's pool).
        non_blocking: Copy call inputs asynchronously (host inputs from pinned memory).
    """

    def __init__(self, fn: Callable[..., Any], examples: Sequence[torch.Tensor], *, warmup: int = 0,
                 pool: Any = None,
                 context: Callable[[], contextlib.AbstractContextManager] = contextlib.nullcontext,
                 before_capture: Callable[[], None] | None = None, non_blocking: bool = False):
        self.non_blocking = bool(non_blocking)
        self.inputs = [torch.empty_like(t) for t in examples]  # empty_like keeps the memory format
        for static, t in zip(self.inputs, examples, strict=True):
            static.copy_(t)
        if warmup:
            def warm():
                with context():
                    for _ in range(warmup):
                        fn(*self.inputs)

            on_side_stream(warm, self.inputs[0].device)
        if before_capture is not None:
            before_capture()
        self.graph = torch.cuda.CUDAGraph()
        with context(), torch.cuda.graph(self.graph, pool=pool):
            self.output = fn(*self.inputs)

    def fits(self, tensors: Sequence[torch.Tensor]) -> bool:
        """Whether ``tensors`` match the captured inputs in number, shape, dtype and device."""
        return len(self.inputs) == len(tensors) and all(
            a.shape == b.shape and a.dtype == b.dtype and a.device == b.device
            for a, b in zip(self.inputs, tensors, strict=True))

    def __call__(self, *tensors: torch.Tensor) -> Any:
        """Copy ``tensors`` into the static inputs and replay; returns the static outputs."""
        for static, t in zip(self.inputs, tensors, strict=True):
            static.copy_(t, non_blocking=self.non_blocking)
        self.graph.replay()
        return self.output
