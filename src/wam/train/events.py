"""TensorBoard event files of a training run (``RUN/tensorboard/``), one point per epoch.

Written when the ``tensorboard`` package is installed (``pip install 'wam[train]'``); without it the
run is the same, with ``history.csv`` only. Tags: ``train/<loss>``, ``val/<loss or metric>``,
``optim/lr``, ``throughput/samples_per_s`` and ``throughput/epoch_s``, and the image
``val/prediction`` (height, true and predicted delta_h and their difference for two validation
samples: :func:`wam.train.picture.prediction_tiles`); the step is the epoch.
``tensorboard --logdir RUN`` shows them.

With ``wandb`` asked for (``--wandb offline`` or ``online``, the ``wandb`` extra), the same points go
to a Weights & Biases run too: offline its files are under ``RUN/wandb`` (``wandb sync RUN/wandb/...``
uploads them); the run's id derives from the run folder, so a resumed run continues the same one.
"""

from __future__ import annotations

import hashlib
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

__all__ = ["EVENTS_DIR", "EpochEvents", "start_wandb"]

EVENTS_DIR = "tensorboard"
_TAGS = {"lr": "optim/lr", "samples_per_s": "throughput/samples_per_s", "epoch_s": "throughput/epoch_s"}


def _tag(key: str) -> str | None:
    if key in _TAGS:
        return _TAGS[key]
    for prefix in ("train_", "val_"):
        if key.startswith(prefix):
            return f"{prefix[:-1]}/{key[len(prefix):]}"
    return None


def start_wandb(run_dir: str | os.PathLike, mode: str, config: Mapping[str, Any]):
    """A Weights & Biases run logging into ``RUN/wandb`` (``mode`` offline or online).

    Raises:
        InputError: the ``wandb`` package is not installed.
    """
    from wam.errors import InputError

    try:
        import wandb
    except ImportError:
        raise InputError(f"--wandb {mode} needs the wandb package (pip install 'wam[wandb]')") from None
    run_dir = Path(run_dir).resolve()
    run_id = hashlib.blake2b(str(run_dir).encode(), digest_size=8).hexdigest()
    (run_dir / "wandb").mkdir(parents=True, exist_ok=True)
    settings = wandb.Settings(silent=True, console="off")
    return wandb.init(mode=mode, dir=str(run_dir), project="wam", name=run_dir.name, id=run_id,
                      resume="allow", config=dict(config), settings=settings)


class EpochEvents:
    """Append a history row per epoch to the run's TensorBoard events (a no-op without tensorboard)
    and, when given one, to a Weights & Biases run (:func:`start_wandb`)."""

    def __init__(self, run_dir: str | os.PathLike, *, wandb_run: Any = None) -> None:
        self._wandb = wandb_run
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            self._writer = None
            return
        self._writer = SummaryWriter(log_dir=str(Path(run_dir) / EVENTS_DIR))

    @property
    def enabled(self) -> bool:
        return self._writer is not None or self._wandb is not None

    def write(self, row: Mapping[str, Any]) -> None:
        step = int(row["epoch"])
        points = {}
        for key, value in row.items():
            tag = _tag(key)
            if tag is not None and isinstance(value, int | float) and math.isfinite(value):
                points[tag] = float(value)
        if self._writer is not None:
            for tag, value in points.items():
                self._writer.add_scalar(tag, value, step)
            self._writer.flush()
        if self._wandb is not None:
            self._wandb.log({**points, "epoch": step}, step=step)

    def image(self, tag: str, rgb: Any, epoch: int) -> None:
        """Add an RGB image ``[height, width, 3]`` (uint8) at step ``epoch``."""
        if self._writer is not None:
            self._writer.add_image(tag, rgb, int(epoch), dataformats="HWC")
            self._writer.flush()
        if self._wandb is not None:
            import wandb

            self._wandb.log({tag: wandb.Image(rgb)}, step=int(epoch))

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._wandb is not None:
            import wandb

            self._wandb.finish()
            # finish can return before the service has written the run file; teardown waits for it.
            wandb.teardown()
