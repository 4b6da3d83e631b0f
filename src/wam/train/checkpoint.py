"""Run folders: save and load world-model checkpoints, and the :class:`WorldModel` predictor.

A run folder holds everything ``wam evaluate`` and the planner need, and what a resumed run needs:

- ``model.safetensors``: the weights of the best epoch (lowest validation loss);
- ``config.json``: the :class:`~wam.train.config.TrainConfig` (model, inputs, ROI, hyper-parameters,
  store path, seed) plus the run status (epoch, best epoch, why it stopped);
- ``norm.json``: the store's normalization (input mean/std, s_H, s_V, tau_H);
- ``history.csv``: one row of losses and validation metrics per epoch;
- ``optimizer.pt``: the last epoch's weights, optimizer, scheduler and RNG states, for resuming.

Files are written to a temporary name and renamed, so a run killed mid-save keeps its previous state.
"""

from __future__ import annotations

import contextlib
import csv
import inspect
import io
import json
import logging
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save

from wam.datasets.torch_dataset import Normalization, channel_indices, normalize_inputs, prediction_inputs
from wam.errors import InputError
from wam.schemas.atomic_store import atomic_write, atomic_write_text
from wam.train.config import TrainConfig
from wam.train.cuda_graph import StaticGraph
from wam.train.device import get_device

__all__ = [
    "GraphedForward",
    "WorldModel",
    "build_run_model",
    "check_run_folder",
    "load_checkpoint",
    "load_training_state",
    "read_history",
    "save_history",
    "save_json",
    "save_training_state",
    "save_weights",
    "unwrap_model",
]

WEIGHTS = "model.safetensors"
CONFIG = "config.json"
NORM = "norm.json"
HISTORY = "history.csv"
STATE = "optimizer.pt"

_log = logging.getLogger(__name__)


def unwrap_model(model: torch.nn.Module) -> torch.nn.Module:
    """The plain module under DDP and ``torch.compile`` wrappers."""
    while True:
        if hasattr(model, "_orig_mod"):
            model = model._orig_mod
        elif isinstance(model, torch.nn.parallel.DistributedDataParallel):
            model = model.module
        else:
            return model


def build_run_model(config: TrainConfig) -> torch.nn.Module:
    """A fresh model of the run's architecture and input channel count, initialised from its seed."""
    from wam.train.models import build_model

    in_channels = len(channel_indices(config.inputs))
    kwargs: dict[str, Any] = {"in_channels": in_channels}
    params = inspect.signature(build_model).parameters
    if "seed" in params:
        kwargs["seed"] = int(config.seed)
    options = dict(config.extra.get("model_options", {}))
    return build_model(config.model, **kwargs, **options)


def save_weights(model: torch.nn.Module, path: str | os.PathLike) -> None:
    """Save a state dict as safetensors (contiguous CPU copies, so channels-last and shared tensors work)."""
    state = {k: v.detach().to("cpu", copy=True).contiguous()
             for k, v in unwrap_model(model).state_dict().items()}
    atomic_write(path, lambda f: f.write(save(state)))


def save_json(obj: Any, path: str | os.PathLike) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True))


def save_history(history: list[dict[str, Any]], path: str | os.PathLike) -> None:
    """Write the per-epoch history as CSV (columns: the union of keys, in first-seen order)."""
    cols: list[str] = []
    for row in history:
        cols += [k for k in row if k not in cols]

    text = io.StringIO(newline="")
    w = csv.DictWriter(text, fieldnames=cols)
    w.writeheader()
    w.writerows(history)
    atomic_write_text(path, text.getvalue())


def save_training_state(state: dict[str, Any], run_dir: str | os.PathLike) -> None:
    """Write ``optimizer.pt`` (last weights, optimizer, scheduler, RNG, counters) atomically."""
    atomic_write(Path(run_dir) / STATE, lambda f: torch.save(state, f))


def load_training_state(run_dir: str | os.PathLike, *, map_location: str | torch.device = "cpu",
                        ) -> dict[str, Any] | None:
    """The resume state of a run folder, or None when it has none."""
    path = Path(run_dir) / STATE
    if not path.exists():
        return None
    try:
        # weights_only: a downloaded optimizer.pt must not run pickled code.
        return torch.load(path, map_location=map_location, weights_only=True)
    except (RuntimeError, OSError, EOFError, pickle.UnpicklingError) as err:
        raise InputError(f"{path}: unreadable resume state ({err})") from err


def read_history(run_dir: str | os.PathLike) -> list[dict[str, float]]:
    """The per-epoch rows of ``history.csv`` (numbers as floats; empty if none)."""
    path = Path(run_dir) / HISTORY
    if not path.exists():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = []
    for row in rows:
        conv: dict[str, Any] = {}
        for k, v in row.items():
            try:
                conv[k] = float(v)
            except (TypeError, ValueError):
                conv[k] = v
        out.append(conv)
    return out


def check_run_folder(run_dir: str | os.PathLike) -> Path:
    """``run_dir`` as a path, once it holds the weights, config and normalization of a trained run.

    Raises:
        InputError: When one of them is missing.
    """
    run = Path(run_dir)
    for name in (WEIGHTS, CONFIG, NORM):
        if not (run / name).exists():
            raise InputError(f"{run}: not a trained run folder (no {name})")
    return run


def load_checkpoint(run_dir: str | os.PathLike, *, device: str | torch.device = "cpu",
                    ) -> tuple[torch.nn.Module, TrainConfig, Normalization]:
    """``(model in eval mode on device, config, normalization)`` from a run folder.

    ``run_dir`` may also name a released artefact (``minslope-dignet-l``): its fetched copy is loaded
    (see :func:`wam.release.resolve_artefact`).

    Raises:
        InputError: When the folder lacks a file or a file is unreadable.
        ArtefactError: When it names an artefact that is neither fetched nor fetchable.
    """
    from wam.release.fetch import resolve_artefact

    run = check_run_folder(resolve_artefact(run_dir))
    config, _ = TrainConfig.load(run / CONFIG)
    try:
        norm = Normalization.from_dict(json.loads((run / NORM).read_text()))
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(f"{run / NORM}: unreadable normalization ({err})") from err
    model = build_run_model(config)
    try:
        state = load_file(os.fspath(run / WEIGHTS))
        model.load_state_dict(state)
    except (RuntimeError, OSError, ValueError, SafetensorError) as err:
        raise InputError(f"{run / WEIGHTS}: weights do not load into {config.model} ({err})") from err
    model.to(device).eval()
    return model, config, norm


class GraphedForward:
    """A model's forward captured into one CUDA graph per input shape, replayed with static buffers.

    An eager dignet-l forward launches ~300 small kernels and on an H200 is bound by the CPU that
    launches them (~9 ms of wall time for ~1.9 ms of GPU work). The planner always ranks the same
    number of candidates, so the shapes repeat: one capture per batch size turns a forward into one
    input copy and one ``graph.replay()``.

    Each new ``(shape, dtype, layout)`` is warmed up on a side stream (cuDNN autotuning and lazy
    initialisation must not happen during capture), captured under ``torch.inference_mode`` (and bf16
    autocast without its weight cache, which would otherwise hold tensors created during capture), and
    replayed. All graphs share one memory pool. If a capture fails (an op that syncs with the host, an
    unsupported kernel) the reason is logged once, kept in :attr:`failure`, and every later call runs
    eagerly.

    The returned tensors are the graph's static outputs: the next call overwrites them, so read or copy
    them first.

    Args:
        model: The network in eval mode; its weights must not be replaced (in-place updates are seen).
        autocast: bf16 autocast on CUDA.
        warmup: Eager forwards on the side stream before each capture.
    """

    def __init__(self, model: torch.nn.Module, *, autocast: bool = False, warmup: int = 3):
        self.model = model
        self.autocast = bool(autocast)
        self.warmup = int(warmup)
        self.failure: str | None = None
        self._graphs: dict[tuple, StaticGraph] = {}
        self._pool: Any = None

    @property
    def captured_shapes(self) -> list[tuple[int, ...]]:
        """Input shapes that have a captured graph."""
        return [key[0] for key in self._graphs]

    def _context(self, device_type: str, *, cache: bool = True) -> contextlib.ExitStack:
        stack = contextlib.ExitStack()
        stack.enter_context(torch.inference_mode())
        stack.enter_context(torch.autocast(device_type, dtype=torch.bfloat16,
                                           enabled=self.autocast and device_type == "cuda",
                                           cache_enabled=cache))
        return stack

    def eager(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The plain forward ``(delta_h_n [B,R,R], volume_n [B])`` in the same precision settings."""
        with self._context(x.device.type):
            dh, vol = self.model(x)
        return dh.float(), vol.float().reshape(-1)

    def _capture(self, x: torch.Tensor) -> StaticGraph:
        if self._pool is None:
            self._pool = torch.cuda.graph_pool_handle()

        def forward(static_x):
            dh, vol = self.model(static_x)
            # The float casts belong in the graph too, so replay leaves fp32 outputs in place.
            return dh.float(), vol.float().reshape(-1)

        return StaticGraph(forward, [x], warmup=self.warmup, pool=self._pool,
                           context=lambda: self._context("cuda", cache=False))

    def __call__(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(delta_h_n [B,R,R], volume_n [B])`` fp32: a graph replay, or eager where no graph can be."""
        if x.device.type != "cuda":
            if self.failure is None:
                self.failure = f"CUDA graphs need a CUDA device, the input is on {x.device}"
            return self.eager(x)
        key = (tuple(x.shape), x.dtype, x.device, x.is_contiguous())
        entry = self._graphs.get(key)
        if entry is None:
            if self.failure is not None:
                return self.eager(x)
            try:
                entry = self._capture(x)
            except Exception as err:  # any capture failure (op, driver, memory) falls back to eager
                self.failure = f"{type(err).__name__}: {err}"
                _log.warning("CUDA graph capture of the %s forward at %s failed, running eagerly: %s",
                             type(self.model).__name__, tuple(x.shape), self.failure)
                torch.cuda.synchronize(x.device)
                return self.eager(x)
            self._graphs[key] = entry
        return entry(x)


class WorldModel:
    """A trained world model for the planner: numpy maps in, physical predictions out.

    Batches are normalized exactly as in training, moved into a reused (pinned, on CUDA) buffer, and
    run under ``torch.inference_mode`` in fp32 (optionally bf16 autocast on CUDA). On CUDA the forward
    of each batch size is captured once into a CUDA graph (see :class:`GraphedForward`) and replayed;
    on the CPU, or where capture fails, it runs eagerly. Both give the same predictions (to fp32
    rounding: cuDNN may pick other algorithms).

    Args:
        model: The network (eval mode).
        config: Its run config.
        norm: Its normalization.
        device: Where it runs.
        autocast: bf16 autocast on CUDA.
        cuda_graphs: Replay captured CUDA graphs on CUDA (ignored on the CPU).
        channels_last: NHWC inputs on CUDA (off: measured slower, GroupNorm copies NHWC back).
    """

    def __init__(self, model: torch.nn.Module, config: TrainConfig, norm: Normalization, *,
                 device: str | torch.device = "cpu", autocast: bool = False, cuda_graphs: bool = True,
                 channels_last: bool = False):
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config
        self.norm = norm
        self.channels = channel_indices(config.inputs)
        cuda = self.device.type == "cuda"
        self.autocast = bool(autocast) and cuda
        self.channels_last = bool(channels_last) and cuda
        self._graphed = GraphedForward(self.model, autocast=self.autocast) if cuda_graphs and cuda else None
        self._host: dict[tuple[int, int], np.ndarray] = {}
        self._pinned: dict[tuple[int, int], torch.Tensor] = {}
        self._dev: dict[tuple[int, int], torch.Tensor] = {}

    @classmethod
    def load(cls, run_dir: str | os.PathLike, device: str | torch.device = "cpu", *,
             autocast: bool = False, cuda_graphs: bool = True) -> WorldModel:
        """Load a run folder (see :func:`load_checkpoint`)."""
        device = get_device(device)
        model, config, norm = load_checkpoint(run_dir, device=device)
        return cls(model, config, norm, device=device, autocast=autocast, cuda_graphs=cuda_graphs)

    @property
    def graph_status(self) -> str:
        """How forwards run: ``"graph"`` (replays), ``"eager"`` (not asked or not CUDA) or
        ``"eager: <why capture failed>"``."""
        if self._graphed is None:
            return "eager"
        if self._graphed.failure is not None:
            return f"eager: {self._graphed.failure}"
        return "graph"

    def _buffers(self, b: int, r: int) -> tuple[np.ndarray, torch.Tensor]:
        key = (b, r)
        if key not in self._host:
            c = len(self.channels)
            if self.device.type == "cuda":
                pinned = torch.empty((b, c, r, r), dtype=torch.float32).pin_memory()
                self._pinned[key] = pinned
                self._host[key] = pinned.numpy()
                fmt = torch.channels_last if self.channels_last else torch.contiguous_format
                self._dev[key] = torch.empty((b, c, r, r), dtype=torch.float32, device=self.device,
                                             memory_format=fmt)
            else:
                t = torch.empty((b, c, r, r), dtype=torch.float32)
                self._host[key] = t.numpy()
                self._dev[key] = t
        return self._host[key], self._dev[key]

    def _forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # Graph outputs are static buffers, overwritten by the next call: callers copy them at once.
        if self._graphed is not None:
            return self._graphed(x)
        with torch.inference_mode(), torch.autocast("cuda", dtype=torch.bfloat16, enabled=self.autocast):
            dh, vol = self.model(x)
        return dh.float(), vol.float().reshape(-1)

    def predict_normalized(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Network outputs ``(delta_h / s_H [B,R,R], V / s_V [B])`` for a normalized input tensor."""
        dh, vol = self._forward(x)
        if self._graphed is not None:
            dh, vol = dh.clone(), vol.clone()
        return dh, vol

    def predict(self, inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Predict a batch of candidates.

        Args:
            inputs: numpy arrays ``height`` ``[B,R,R]`` (m), ``normals`` ``[B,3,R,R]``, ``sweep``,
                ``dig_depth`` (m) and ``valid`` (``[B,R,R]``); NaN allowed where ``valid`` is 0.

        Returns:
            ``(delta_h_m [B,R,R], volume_m3 [B])``; delta_h is NaN on invalid cells.
        """
        height, normals, sweep, dig, valid = prediction_inputs(inputs)
        b, r = height.shape[0], height.shape[-1]
        host, dev = self._buffers(b, r)
        normalize_inputs(height, normals, sweep, dig, valid, norm=self.norm, channels=self.channels,
                         source="world model inputs", out=host)
        if self.device.type == "cuda":
            dev.copy_(self._pinned[(b, r)], non_blocking=True)
        dh_n, vol_n = self._forward(dev)
        # .cpu() copies (and synchronises) before the next call can overwrite a graph's outputs.
        dh = dh_n.cpu().numpy() * np.float32(self.norm.s_h_m)
        vol = vol_n.cpu().numpy() * np.float32(self.norm.s_v_m3)
        dh[~valid.astype(bool)] = np.nan
        return dh, vol
