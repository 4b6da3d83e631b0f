"""The training configuration: every hyper-parameter of a run, saved as ``config.json``.

``wam train`` builds its flags from this dataclass (:mod:`wam.cli.options`): a default and its help
are written here once. ``__post_init__`` refuses a value out of range in one line, whether it came
from the command line, a saved ``config.json`` or Python.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wam.datasets.channels import INPUT_SETS
from wam.errors import InputError, check_choice, check_device, check_range
from wam.schemas.atomic_store import atomic_write_text

__all__ = ["COMPILE_MODES", "DATA_MODES", "WANDB_MODES", "TrainConfig"]

DATA_MODES = ("auto", "resident", "stream")
COMPILE_MODES = ("default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs")
WANDB_MODES = ("off", "offline", "online")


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
        balanced: Group-balanced epoch sampling (each episode equally likely; ``--no-balance``:
            plain shuffling).
        data_mode: ``"auto"``, ``"resident"`` (the split held on the device) or ``"stream"`` (read by
            chunks).
        time_budget_s: Stop (resumably) before an epoch would end past this many seconds.
        checkpoint_every: Also save the resume state every this many optimizer steps within an epoch
            (0: at the end of each epoch only), so a killed run loses at most that many steps.
        wandb: Also log each epoch to Weights & Biases: ``"offline"`` (files under ``RUN/wandb``,
            ``wandb sync`` uploads them later), ``"online"`` or ``"off"``; needs the ``wandb`` extra.
        roi_cells: ROI side in cells, filled from the store.
        domain: Store domain, filled from the store.
    """

    model: str = field(default="dignet-l", metadata={"help": "architecture name (see `wam models`)"})
    data: str = field(default="", metadata={"help": "sample store (zarr folder)", "metavar": "STORE"})
    inputs: str = field(default="H+N+A", metadata={"choices": tuple(INPUT_SETS)})
    epochs: int = 100
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-2
    lambda_v: float = 1.0
    plateau_factor: float = 0.5
    plateau_patience: int = 4
    min_lr: float = 1e-6
    early_stop_patience: int = field(default=10, metadata={"flag": "--patience"})
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    channels_last: bool = False
    cuda_graphs: bool = True
    compile: bool = False
    compile_mode: str = field(default="default", metadata={"choices": COMPILE_MODES})
    balanced: bool = field(default=True, metadata={"flag": "--balance"})
    data_mode: str = field(default="auto", metadata={"choices": DATA_MODES})
    time_budget_s: float | None = None
    checkpoint_every: int = field(default=0, metadata={
        "help": "also save the resume state every N optimizer steps (0: per epoch only)", "metavar": "N"})
    wandb: str = field(default="off", metadata={
        "choices": WANDB_MODES, "help": "also log each epoch to Weights & Biases (offline: in RUN/wandb)"})
    roi_cells: int | None = field(default=None, metadata={"cli": False})
    domain: str | None = field(default=None, metadata={"cli": False})
    extra: dict[str, Any] = field(default_factory=dict)

    # Fields that may change when a run is resumed without invalidating it.
    # Memory format and graph capture change the kernels, not the math.
    RESUMABLE_CHANGES = ("epochs", "time_budget_s", "device", "compile", "compile_mode", "data", "data_mode",
                         "early_stop_patience", "channels_last", "cuda_graphs", "checkpoint_every", "wandb")

    def __post_init__(self):
        check_range("epochs", self.epochs, low=1)
        check_range("batch_size", self.batch_size, low=1)
        check_range("lr", self.lr, low=0)
        check_range("weight_decay", self.weight_decay, low=0)
        check_range("lambda_v", self.lambda_v, low=0)
        check_range("plateau_factor", self.plateau_factor, low=0, high=1, low_open=True, high_open=True)
        check_range("plateau_patience", self.plateau_patience, low=0)
        check_range("min_lr", self.min_lr, low=0)
        check_range("--patience", self.early_stop_patience, low=1)
        check_range("time_budget_s", self.time_budget_s, low=0, optional=True)
        check_range("--checkpoint-every", self.checkpoint_every, low=0)
        for flag, value in (("--epochs", self.epochs), ("--batch-size", self.batch_size),
                            ("--checkpoint-every", self.checkpoint_every),
                            ("--plateau-patience", self.plateau_patience),
                            ("--patience", self.early_stop_patience), ("--seed", self.seed)):
            if isinstance(value, bool) or not isinstance(value, int):
                raise InputError(f"{flag} must be an integer, got {value!r}")
        check_choice("inputs", self.inputs, INPUT_SETS)
        check_choice("data_mode", self.data_mode, DATA_MODES)
        check_choice("compile_mode", self.compile_mode, COMPILE_MODES)
        check_choice("wandb", self.wandb, WANDB_MODES)
        check_device("device", self.device)
        if not self.model:
            raise InputError("--model must name an architecture (see `wam models`)")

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
