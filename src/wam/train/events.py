"""TensorBoard event files of a training run (``RUN/tensorboard/``), one point per epoch.

Written when the ``tensorboard`` package is installed (``pip install 'wam[train]'``); without it the
run is the same, with ``history.csv`` only. Tags: ``train/<loss>``, ``val/<loss or metric>``,
``optim/lr``, ``throughput/samples_per_s`` and ``throughput/epoch_s``, and the image
``val/prediction`` (height, true and predicted delta_h and their difference for two validation
samples: :func:`wam.train.picture.prediction_tiles`); the step is the epoch.
``tensorboard --logdir RUN`` shows them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["EVENTS_DIR", "EpochEvents"]

EVENTS_DIR = "tensorboard"
_TAGS = {"lr": "optim/lr", "samples_per_s": "throughput/samples_per_s", "epoch_s": "throughput/epoch_s"}


def _tag(key: str) -> str | None:
    if key in _TAGS:
        return _TAGS[key]
    for prefix in ("train_", "val_"):
        if key.startswith(prefix):
            return f"{prefix[:-1]}/{key[len(prefix):]}"
    return None


class EpochEvents:
    """Append a history row per epoch to the run's TensorBoard events (a no-op without tensorboard)."""

    def __init__(self, run_dir: str | os.PathLike) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            self._writer = None
            return
        self._writer = SummaryWriter(log_dir=str(Path(run_dir) / EVENTS_DIR))

    @property
    def enabled(self) -> bool:
        return self._writer is not None

    def write(self, row: Mapping[str, Any]) -> None:
        if self._writer is None:
            return
        step = int(row["epoch"])
        for key, value in row.items():
            tag = _tag(key)
            if tag is not None and isinstance(value, int | float) and math.isfinite(value):
                self._writer.add_scalar(tag, float(value), step)
        self._writer.flush()

    def image(self, tag: str, rgb: Any, epoch: int) -> None:
        """Add an RGB image ``[height, width, 3]`` (uint8) at step ``epoch``."""
        if self._writer is None:
            return
        self._writer.add_image(tag, rgb, int(epoch), dataformats="HWC")
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
