"""Evaluate a run folder on a split of a store: physical metrics, latency, and the facts tables need.

``evaluate_run`` writes ``metrics_<split>.json`` into the run folder (or ``out``): the metrics of
:mod:`wam.train.metrics`, the median batch-1 and batch-5 forward latency on the device used, the
parameter counts (ours and the paper's), and the run's model, inputs, ROI, domain and split sizes.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from wam.datasets.torch_dataset import open_split
from wam.errors import InputError
from wam.train.checkpoint import load_checkpoint, save_json
from wam.train.device import get_device
from wam.train.latency import device_name, measure_latency
from wam.train.metrics import reference_baselines, train_mean_volume_m3
from wam.train.trainer import evaluate_split

__all__ = ["evaluate_run", "metrics_path"]


def metrics_path(run_dir: str | os.PathLike, split: str) -> Path:
    """Where ``evaluate_run`` writes the metrics of ``split`` by default."""
    return Path(run_dir) / f"metrics_{split}.json"


def evaluate_run(run_dir: str | os.PathLike, *, data: str | os.PathLike | None = None, split: str = "test",
                 device: str = "auto", batch_size: int = 256, out: str | os.PathLike | None = None,
                 latency: bool = True, latency_repeats: int = 50, store: Any = None) -> dict[str, Any]:
    """Metrics of a trained run on ``split`` of a store, written as JSON.

    Args:
        run_dir: The run folder.
        data: Store path; default the one the run was trained on.
        split: ``"test"``, ``"val"`` or ``"train"``.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``.
        batch_size: Evaluation batch size (does not change the pooled metrics).
        out: JSON path; default ``<run_dir>/metrics_<split>.json``.
        latency: Also time batch-1 and batch-5 forwards (FP32, the paper's convention).
        latency_repeats: Timed forwards per batch size.
        store: An already open ``SampleStore`` (overrides ``data``).

    Raises:
        InputError: Not a run folder, an empty split, or a store whose ROI differs from the run's.
    """
    from wam.schemas.store import SampleStore
    from wam.train.models import count_parameters

    dev = get_device(device)
    model, config, norm = load_checkpoint(run_dir, device=dev)
    path = os.fspath(data) if data is not None else config.data
    store = store if store is not None else SampleStore.open(path)
    if config.roi_cells and int(store.roi_cells) != int(config.roi_cells):
        raise InputError(f"{path}: ROI of {store.roi_cells} cells, but {run_dir} was trained on "
                         f"{config.roi_cells}")
    sp = open_split(store, split, inputs=config.inputs, device=dev, norm=norm)
    if len(sp) == 0:
        raise InputError(f"{path}: the {split} split is empty")
    t0 = time.perf_counter()
    # Contiguous, as the trainer's default: GroupNorm copies channels-last tensors back (docs/training.md).
    result = evaluate_split(model, sp, norm=norm, batch_size=batch_size, amp=False,
                            channels_last=config.channels_last and dev.type == "cuda")
    eval_s = time.perf_counter() - t0
    counts = count_parameters(model)
    train_n = len(np.asarray(store.split_indices("train")))
    record: dict[str, Any] = {
        "run": os.fspath(run_dir),
        "model": config.model,
        "inputs": config.inputs,
        "roi_cells": int(store.roi_cells),
        "roi_size_m": _attr(store, "roi_size_m"),
        "resolution_m": _attr(store, "resolution_m"),
        "domain": str(getattr(store, "domain", None) or _attr(store, "domain") or "unknown"),
        "store": os.fspath(path),
        "split": split,
        "train_n": train_n,
        "split_n": len(sp),
        "parameters": counts.trained,
        "parameters_ema": counts.ema,
        "paper_parameters": float(getattr(model, "paper_params", float("nan"))),
        "device": device_name(dev),
        "eval_s": eval_s,
        **{k: v for k, v in result.items()},
        # From the split already loaded for the model, not a second read of the store.
        **reference_baselines(sp, mean_volume_m3=train_mean_volume_m3(store)),
    }
    if latency:
        lat = measure_latency(model, in_channels=sp.in_channels, roi_cells=sp.roi_cells, device=dev,
                              repeats=latency_repeats)
        record["latency_b1_ms"] = lat[1]
        record["latency_b5_ms"] = lat[5]
    save_json(_finite_or_none(record), Path(out) if out is not None else metrics_path(run_dir, split))
    return record


def _attr(store: Any, key: str) -> Any:
    try:
        value = dict(store.attrs).get(key)
    except (AttributeError, TypeError):
        return None
    return value if isinstance(value, (int, float, str)) or value is None else str(value)


def _finite_or_none(record: dict[str, Any]) -> dict[str, Any]:
    # JSON has no NaN: write null, and tables print "-".
    out = {}
    for k, v in record.items():
        if isinstance(v, float) and not np.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return json.loads(json.dumps(out))
