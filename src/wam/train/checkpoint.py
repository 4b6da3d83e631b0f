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

import csv
import inspect
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from wam.datasets.torch_dataset import Normalization, channel_indices, normalize_inputs
from wam.errors import InputError
from wam.train.config import TrainConfig

__all__ = [
    "WorldModel",
    "build_run_model",
    "load_checkpoint",
    "load_training_state",
    "read_history",
    "resolve_device",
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


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def save_weights(model: torch.nn.Module, path: str | os.PathLike) -> None:
    """Save a state dict as safetensors (contiguous CPU copies, so channels-last and shared tensors work)."""
    state = {k: v.detach().to("cpu", copy=True).contiguous()
             for k, v in unwrap_model(model).state_dict().items()}
    _atomic(Path(path), lambda p: save_file(state, os.fspath(p)))


def save_json(obj: Any, path: str | os.PathLike) -> None:
    _atomic(Path(path), lambda p: Path(p).write_text(json.dumps(obj, indent=2, sort_keys=True)))


def save_history(history: list[dict[str, Any]], path: str | os.PathLike) -> None:
    """Write the per-epoch history as CSV (columns: the union of keys, in first-seen order)."""
    cols: list[str] = []
    for row in history:
        cols += [k for k in row if k not in cols]

    def write(p):
        with open(p, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            w.writerows(history)

    _atomic(Path(path), write)


def save_training_state(state: dict[str, Any], run_dir: str | os.PathLike) -> None:
    """Write ``optimizer.pt`` (last weights, optimizer, scheduler, RNG, counters) atomically."""
    _atomic(Path(run_dir) / STATE, lambda p: torch.save(state, p))


def load_training_state(run_dir: str | os.PathLike, *, map_location: str | torch.device = "cpu",
                        ) -> dict[str, Any] | None:
    """The resume state of a run folder, or None when it has none."""
    path = Path(run_dir) / STATE
    if not path.exists():
        return None
    try:
        return torch.load(path, map_location=map_location, weights_only=False)
    except (RuntimeError, OSError, EOFError) as err:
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


def load_checkpoint(run_dir: str | os.PathLike, *, device: str | torch.device = "cpu",
                    ) -> tuple[torch.nn.Module, TrainConfig, Normalization]:
    """``(model in eval mode on device, config, normalization)`` from a run folder.

    Raises:
        InputError: When the folder lacks a file or a file is unreadable.
    """
    run = Path(run_dir)
    for name in (WEIGHTS, CONFIG, NORM):
        if not (run / name).exists():
            raise InputError(f"{run}: not a trained run folder (no {name})")
    config, _ = TrainConfig.load(run / CONFIG)
    try:
        norm = Normalization.from_dict(json.loads((run / NORM).read_text()))
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(f"{run / NORM}: unreadable normalization ({err})") from err
    model = build_run_model(config)
    try:
        state = load_file(os.fspath(run / WEIGHTS))
        model.load_state_dict(state)
    except (RuntimeError, OSError, ValueError) as err:
        raise InputError(f"{run / WEIGHTS}: weights do not load into {config.model} ({err})") from err
    model.to(device).eval()
    return model, config, norm


class WorldModel:
    """A trained world model for the planner: numpy maps in, physical predictions out.

    Batches are normalized exactly as in training, moved into a reused (pinned, on CUDA) buffer, and
    run under ``torch.inference_mode`` in fp32 (optionally bf16 autocast on CUDA).

    Args:
        model: The network (eval mode).
        config: Its run config.
        norm: Its normalization.
        device: Where it runs.
        autocast: bf16 autocast on CUDA.
    """

    def __init__(self, model: torch.nn.Module, config: TrainConfig, norm: Normalization, *,
                 device: str | torch.device = "cpu", autocast: bool = False):
        self.device = torch.device(device)
        self.model = model.to(self.device).eval()
        self.config = config
        self.norm = norm
        self.channels = channel_indices(config.inputs)
        self.autocast = bool(autocast) and self.device.type == "cuda"
        self._host: dict[tuple[int, int], np.ndarray] = {}
        self._pinned: dict[tuple[int, int], torch.Tensor] = {}
        self._dev: dict[tuple[int, int], torch.Tensor] = {}

    @classmethod
    def load(cls, run_dir: str | os.PathLike, device: str | torch.device = "cpu", *,
             autocast: bool = False) -> WorldModel:
        """Load a run folder (see :func:`load_checkpoint`)."""
        device = resolve_device(device)
        model, config, norm = load_checkpoint(run_dir, device=device)
        return cls(model, config, norm, device=device, autocast=autocast)

    def _buffers(self, b: int, r: int) -> tuple[np.ndarray, torch.Tensor]:
        key = (b, r)
        if key not in self._host:
            c = len(self.channels)
            if self.device.type == "cuda":
                pinned = torch.empty((b, c, r, r), dtype=torch.float32).pin_memory()
                self._pinned[key] = pinned
                self._host[key] = pinned.numpy()
                self._dev[key] = torch.empty((b, c, r, r), dtype=torch.float32, device=self.device)
            else:
                t = torch.empty((b, c, r, r), dtype=torch.float32)
                self._host[key] = t.numpy()
                self._dev[key] = t
        return self._host[key], self._dev[key]

    def predict_normalized(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Network outputs ``(delta_h / s_H [B,R,R], V / s_V [B])`` for a normalized input tensor."""
        with torch.inference_mode(), torch.autocast("cuda", dtype=torch.bfloat16, enabled=self.autocast):
            dh, vol = self.model(x)
        return dh.float(), vol.float().reshape(-1)

    def predict(self, inputs: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Predict a batch of candidates.

        Args:
            inputs: numpy arrays ``height`` ``[B,R,R]`` (m), ``normals`` ``[B,3,R,R]``, ``sweep``,
                ``dig_depth`` (m) and ``valid`` (``[B,R,R]``); NaN allowed where ``valid`` is 0.

        Returns:
            ``(delta_h_m [B,R,R], volume_m3 [B])``; delta_h is NaN on invalid cells.
        """
        try:
            height, normals = np.asarray(inputs["height"]), np.asarray(inputs["normals"])
            sweep, dig, valid = (np.asarray(inputs[k]) for k in ("sweep", "dig_depth", "valid"))
        except KeyError as err:
            raise InputError(f"world model inputs: missing {err.args[0]!r}") from err
        if height.ndim == 2:  # one candidate
            height, normals, sweep, dig, valid = (a[None] for a in (height, normals, sweep, dig, valid))
        b, r = height.shape[0], height.shape[-1]
        host, dev = self._buffers(b, r)
        normalize_inputs(height, normals, sweep, dig, valid, norm=self.norm, channels=self.channels,
                         source="world model inputs", out=host)
        if self.device.type == "cuda":
            dev.copy_(self._pinned[(b, r)], non_blocking=True)
        x = dev.contiguous(memory_format=torch.channels_last) if self.device.type == "cuda" else dev
        dh_n, vol_n = self.predict_normalized(x)
        dh = dh_n.cpu().numpy() * np.float32(self.norm.s_h_m)
        vol = vol_n.cpu().numpy() * np.float32(self.norm.s_v_m3)
        dh[~valid.astype(bool)] = np.nan
        return dh, vol


def resolve_device(device: str | torch.device | None) -> torch.device:
    """``"auto"``/None -> CUDA when available, else CPU; anything else as given (checked)."""
    if device is None or str(device) == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"device {device!r} requested but CUDA is not available")
    return dev
