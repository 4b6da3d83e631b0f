"""The training configuration: every hyper-parameter of a run, saved as ``config.json``."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wam.errors import InputError
from wam.schemas.atomic_store import atomic_write_text

__all__ = ["TrainConfig"]


@dataclass
class TrainConfig:
    """Hyper-parameters and provenance of one world-model run (defaults are the paper's).

    Attributes:
        model: Registered architecture name (``wam.train.models.MODELS``).
        data: Store path.
        inputs: Input subset: ``"H"``, ``"H+N"``, ``"H+A"`` or ``"H+N+A"``.
        epochs: Maximum epochs (the paper: up to 100).
        batch_size: Samples per optimizer step per process (the paper: 32).
        lr: AdamW initial learning rate (the paper: 1e-3).
        weight_decay: AdamW decoupled weight decay (torch's default, 0.01).
        lambda_v: Weight of the volume loss (the paper: 1).
        plateau_factor: ReduceLROnPlateau factor on the validation loss.
        plateau_patience: Epochs without improvement before the learning rate drops.
        min_lr: Floor of the learning rate.
        early_stop_patience: Epochs without improvement before training stops.
        seed: Seeds torch, numpy and the epoch orders.
        device: ``"auto"`` (CUDA when available), ``"cpu"``, ``"cuda"``, ``"cuda:1"``.
        amp: bf16 autocast on CUDA (ignored on the CPU, which trains in fp32).
        channels_last: NHWC memory format on CUDA (off by default: measured slower, because
            GroupNorm copies NHWC tensors back to contiguous; see docs/training.md).
        cuda_graphs: Capture the whole training step (forward, loss, backward, AdamW, a model's
            after-step hook) in one CUDA graph and replay it; used on one CUDA device when every
            batch of an epoch has the same size (drop_last), without ``compile``; ignored on the CPU.
        compile: Wrap the model in ``torch.compile``.
        compile_mode: ``torch.compile`` mode (``"default"``, ``"max-autotune-no-cudagraphs"``...).
        balanced: Group-balanced epoch sampling (each episode equally likely).
        data_mode: ``"auto"``, ``"resident"`` or ``"stream"``.
        time_budget_s: Stop (resumably) before an epoch would end past this many seconds.
        roi_cells: ROI side in cells, filled from the store.
        domain: Store domain, filled from the store.
    """

    model: str = "dignet-l"
    data: str = ""
    inputs: str = "H+N+A"
    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-2
    lambda_v: float = 1.0
    plateau_factor: float = 0.5
    plateau_patience: int = 4
    min_lr: float = 1e-6
    early_stop_patience: int = 10
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    channels_last: bool = False
    cuda_graphs: bool = True
    compile: bool = False
    compile_mode: str = "default"
    balanced: bool = True
    data_mode: str = "auto"
    time_budget_s: float | None = None
    roi_cells: int | None = None
    domain: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    # Fields that may change when a run is resumed without invalidating it.
    # Memory format and graph capture change the kernels, not the math.
    RESUMABLE_CHANGES = ("epochs", "time_budget_s", "device", "compile", "compile_mode", "data", "data_mode",
                         "early_stop_patience", "channels_last", "cuda_graphs")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TrainConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise InputError(f"config: unknown keys {unknown}")
        return cls(**d)

    def save(self, path: str | os.PathLike, *, extra: dict[str, Any] | None = None) -> None:
        """Write ``config.json`` atomically (with optional run-status keys beside the config)."""
        body = {"config": self.to_dict(), **(extra or {})}
        path = Path(path)
        atomic_write_text(path, json.dumps(body, indent=2, sort_keys=True))

    @classmethod
    def load(cls, path: str | os.PathLike) -> tuple[TrainConfig, dict[str, Any]]:
        """``(config, status)`` from a ``config.json``."""
        path = Path(path)
        try:
            body = json.loads(path.read_text())
            cfg = cls.from_dict(body.pop("config"))
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise InputError(f"{path}: not a readable run config ({err})") from err
        return cfg, body

    def differences(self, other: TrainConfig) -> list[str]:
        """Fields that differ and would make resuming ``other`` as ``self`` invalid."""
        a, b = self.to_dict(), other.to_dict()
        return [k for k in a if k not in self.RESUMABLE_CHANGES and a[k] != b[k]]
