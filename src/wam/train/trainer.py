"""The one trainer every architecture and every domain shares.

AdamW (batch 32, lr 1e-3), up to 100 epochs over group-balanced epochs, ReduceLROnPlateau and early
stopping on the validation loss (the paper's loss, pooled over the whole validation split), seeded.
On CUDA: bf16 autocast, the split resident on the GPU, the whole step captured in a CUDA graph
(:class:`CapturedStep`), optional channels-last and ``torch.compile``; on the CPU: fp32, eager.
Every epoch saves the run folder (see :mod:`wam.train.checkpoint`), so a killed or
time-boxed run resumes from its last finished epoch with the same result as an uninterrupted one.

Launched by ``torchrun`` (``WORLD_SIZE > 1``) it trains with DistributedDataParallel: every rank
draws the same balanced epoch order and takes a strided share of it (DistributedSampler style);
rank 0 alone prints and writes the run folder, and a time budget stops every rank at the same step.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from wam.datasets.torch_dataset import Normalization, open_split, shard_indices
from wam.errors import InputError
from wam.train.checkpoint import (
    CONFIG,
    HISTORY,
    NORM,
    WEIGHTS,
    WorldModel,
    build_run_model,
    load_training_state,
    read_history,
    save_history,
    save_json,
    save_training_state,
    save_weights,
    unwrap_model,
)
from wam.train.config import TrainConfig
from wam.train.cuda_graph import StaticGraph, on_side_stream
from wam.train.device import get_device
from wam.train.events import EpochEvents, start_wandb
from wam.train.loss import pixel_weights, world_model_loss
from wam.train.metrics import MetricAccumulator
from wam.train.picture import prediction_tiles

__all__ = ["CapturedStep", "TrainResult", "evaluate_split", "train", "training_throughput"]


@dataclass
class TrainResult:
    """What :func:`train` did.

    Attributes:
        run_dir: The run folder.
        status: ``"done"`` (all epochs), ``"early-stopped"``, ``"time-budget"`` (resumable) or
            ``"already-finished"``.
        epochs_completed: Epochs in the run so far (all invocations).
        epochs_this_call: Epochs trained by this call.
        best_epoch: Epoch (1-based) with the lowest validation loss.
        best_val_loss: That loss.
        history: Per-epoch rows (as in ``history.csv``).
    """

    run_dir: Path
    status: str
    epochs_completed: int
    epochs_this_call: int
    best_epoch: int
    best_val_loss: float
    history: list[dict[str, Any]] = field(default_factory=list)


@dataclass
class _Dist:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, device: torch.device) -> _Dist:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world <= 1:
            return cls()
        import torch.distributed as dist

        local = int(os.environ.get("LOCAL_RANK", "0"))
        if not dist.is_initialized():
            dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
        return cls(dist.get_rank(), dist.get_world_size(), local)


def _open_store(path: str):
    from wam.schemas.store import SampleStore

    return SampleStore.open(path)


def _forward(model: torch.nn.Module, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    dh, vol = model(x)
    return dh, vol.reshape(-1)


class CapturedStep:
    """A whole training step captured into one CUDA graph and replayed (PyTorch's "whole network
    capture" recipe).

    ``step(*tensors)`` is one optimizer step on a batch (forward, loss, backward, optimizer step and
    any after-step hook) returning a tensor of loss terms. It may read only its arguments and the
    model's and optimizer's tensors, and must not synchronise with the host; the optimizer must be
    ``capturable`` with a tensor learning rate, so a scheduler's in-place ``fill_`` reaches the graph.

    The first ``warmup`` calls run ``step`` eagerly on a side stream, as the recipe asks (cuDNN
    autotuning, the optimizer's lazy state and autograd's allocations happen outside the capture);
    they are real training steps, so the trajectory is the eager one. The next call copies its batch
    into static tensors, runs ``before_capture`` (``opt.zero_grad(set_to_none=True)``: gradients are
    then allocated in the graph's pool), captures ``step`` on them and replays it; every later call
    copies its batch into the static tensors and replays. A batch of another shape or dtype runs
    eagerly (e.g. a short last batch); a capture that fails is logged once with its reason
    (:attr:`failure`) and every later step runs eagerly.

    The returned tensor is the graph's static output: the next call overwrites it.

    Args:
        step: The step function.
        warmup: Eager steps before the capture (the recipe's 3; DDP would need 11).
        before_capture: Called right before the capture.
        log: Receives the one line that says why a capture failed (None: the logging module).
    """

    def __init__(self, step: Callable[..., torch.Tensor], *, warmup: int = 3,
                 before_capture: Callable[[], None] | None = None,
                 log: Callable[[str], None] | None = None):
        self.step = step
        self.warmup = int(warmup)
        self.before_capture = before_capture
        self.log = log
        self.failure: str | None = None
        self.eager_steps = 0
        self.replays = 0
        self._graph: StaticGraph | None = None

    @property
    def captured(self) -> bool:
        """Whether the step has been captured (later steps replay it)."""
        return self._graph is not None

    def _eager(self, tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
        self.eager_steps += 1
        return self.step(*tensors)

    def _warm(self, tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
        self.eager_steps += 1
        dev = tensors[0].device
        if dev.type != "cuda":
            return self.step(*tensors)
        return on_side_stream(lambda: self.step(*tensors), dev)

    def _capture(self, tensors: tuple[torch.Tensor, ...]) -> torch.Tensor:
        self._graph = StaticGraph(self.step, tensors, before_capture=self.before_capture)
        # Capture records without computing: replay once for this batch.
        self.replays += 1
        return self._graph(*tensors)

    def __call__(self, *tensors: torch.Tensor) -> torch.Tensor:
        if self._graph is not None:
            if not self._graph.fits(tensors):
                return self._eager(tensors)
            self.replays += 1
            return self._graph(*tensors)
        if self.failure is not None or self.eager_steps < self.warmup:
            return self._warm(tensors) if self.failure is None else self._eager(tensors)
        try:
            return self._capture(tensors)
        except Exception as err:  # any capture failure (op, driver, memory) falls back to eager
            self.failure = f"{type(err).__name__}: {err}"
            self._graph = None
            message = f"CUDA graph capture of the training step failed, training eagerly: {self.failure}"
            (self.log or logging.getLogger(__name__).warning)(message)
            if tensors[0].device.type == "cuda":
                torch.cuda.synchronize(tensors[0].device)
            return self._eager(tensors)


def _make_step(net: torch.nn.Module, model: torch.nn.Module, opt: torch.optim.Optimizer, *,
               amp: bool, channels_last: bool, tau_n: float, lambda_v: float,
               autocast_cache: bool = True) -> Callable[..., torch.Tensor]:
    """One optimizer step on ``(x, delta_h, valid, volume, volume_valid)``, returning the loss terms
    ``[total, terrain, volume, auxiliary]`` (detached): the eager step and the one a graph captures.

    ``autocast_cache=False`` in a graph: autocast's cache of bf16 weight copies would otherwise keep
    tensors made during capture instead of re-casting the updated weights on each replay.
    """
    device_type = next(model.parameters()).device.type
    has_aux = callable(getattr(model, "auxiliary_loss", None))
    after_step = getattr(model, "after_optimizer_step", None)

    def step(x: torch.Tensor, delta_h: torch.Tensor, valid: torch.Tensor, volume: torch.Tensor,
             volume_valid: torch.Tensor) -> torch.Tensor:
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast(device_type, dtype=torch.bfloat16, enabled=amp, cache_enabled=autocast_cache):
            dh, vol = _forward(net, x)
            aux = model.auxiliary_loss(x, delta_h, valid) if has_aux else None
        parts = world_model_loss(dh.float(), vol.float(), delta_h, volume, valid, volume_valid,
                                 tau_n=tau_n, lambda_v=lambda_v, auxiliary=aux)
        opt.zero_grad(set_to_none=True)
        parts.total.backward()
        opt.step()
        if after_step is not None:
            after_step()  # Terrain-JEPA's EMA: in the graph too (a foreach lerp, no host sync)
        return torch.stack([parts.total.detach(), parts.terrain.detach(), parts.volume.detach(),
                            parts.auxiliary.detach()])

    return step


def _optimizer_mode(opt: torch.optim.Optimizer, *, device: torch.device, capturable: bool) -> None:
    """Put AdamW (fresh or just loaded from a state of either mode) in graph or eager mode.

    A graph bakes a float learning rate into its kernels, so capturable mode holds it as a device
    tensor that ReduceLROnPlateau updates in place; the step counters move to the device with it.
    A loaded state replaces the groups' flags, so they are set again here.
    """
    cuda = device.type == "cuda"
    for group in opt.param_groups:
        lr = float(group["lr"])
        group["lr"] = torch.tensor(lr, dtype=torch.float32, device=device) if capturable else lr
        group["capturable"] = capturable
        group["fused"] = True if cuda else None
    on_device = capturable or cuda
    for state in opt.state.values():
        if "step" in state:
            state["step"] = torch.tensor(float(state["step"]), dtype=torch.float32,
                                         device=device if on_device else "cpu")


def evaluate_split(model: torch.nn.Module, split, *, norm: Normalization, batch_size: int = 256,
                   amp: bool = False, channels_last: bool = False, lambda_v: float = 1.0,
                   ) -> dict[str, float]:
    """Pooled validation loss terms and physical metrics of ``model`` over a whole split.

    The loss is pooled over the split (sum of weighted errors over sum of weights), not averaged over
    batches, so it does not depend on the batch size.
    """
    device = split.device
    model.eval()
    acc = MetricAccumulator(tau_h_m=norm.tau_h_m)
    sums = torch.zeros(4, dtype=torch.float64, device=device)
    order = np.arange(len(split))
    with torch.no_grad(), torch.autocast(device.type, dtype=torch.bfloat16,
                                         enabled=amp and device.type == "cuda"):
        for batch in split.batches(order, batch_size=batch_size):
            x = batch.x.contiguous(memory_format=torch.channels_last) if channels_last else batch.x
            dh, vol = _forward(model, x)
            dh, vol = dh.float(), vol.float()
            w = pixel_weights(batch.delta_h, batch.valid, tau_n=norm.tau_n)
            err = torch.where(w > 0, (dh - batch.delta_h).abs(), torch.zeros((), device=device))
            verr = torch.nn.functional.smooth_l1_loss(vol, batch.volume, beta=1.0, reduction="none")
            verr = torch.where(batch.volume_valid, verr, torch.zeros((), device=device))
            sums += torch.stack([(w * err).sum(), w.sum(), verr.sum(),
                                 batch.volume_valid.sum()]).double()
            acc.update(dh * norm.s_h_m, batch.delta_h * norm.s_h_m, batch.valid,
                       vol * norm.s_v_m3, batch.volume * norm.s_v_m3, batch.volume_valid)
    t_num, t_den, v_num, v_den = sums.cpu().tolist()
    terrain = t_num / max(t_den, 1.0)
    volume = v_num / max(v_den, 1.0)
    return {"loss": terrain + lambda_v * volume, "terrain_loss": terrain, "volume_loss": volume,
            **acc.compute()}


def _check_resume(run: Path, config: TrainConfig) -> dict[str, Any]:
    if not (run / CONFIG).exists():
        return {}
    old, status = TrainConfig.load(run / CONFIG)
    diff = config.differences(old)
    if diff:
        raise InputError(f"{run}: holds a run with different settings ({', '.join(diff)}); "
                         "use another --out or the same settings to resume")
    return status


def _rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    # The training state is loaded with map_location=device, which moves these byte tensors to the GPU
    # too; both setters take CPU tensors only.
    torch.set_rng_state(state["torch"].cpu())
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all([s.cpu() for s in state["cuda"]])


def _any_rank(flag: bool, dist: _Dist, device: torch.device) -> bool:
    """Whether any rank raises ``flag``: ranks stop together, or the others hang in DDP's all-reduce."""
    if dist.world_size <= 1:
        return flag
    import torch.distributed as tdist

    votes = torch.tensor([float(flag)], device=device)
    tdist.all_reduce(votes, op=tdist.ReduceOp.MAX)
    return bool(votes.item())


def _silent(_line: str) -> None:
    pass


@dataclass(frozen=True)
class _Modes:
    """What the device allows of the config's speed options."""

    cuda: bool
    amp: bool
    channels_last: bool
    graphs: bool

    @classmethod
    def of(cls, config: TrainConfig, device: torch.device, dist: _Dist, say: Callable[[str], None]) -> _Modes:
        cuda = device.type == "cuda"
        if cuda:
            torch.backends.cudnn.benchmark = True
            torch.backends.cuda.matmul.allow_tf32 = True
            torch.backends.cudnn.allow_tf32 = True
        graphs = config.cuda_graphs and cuda
        if graphs and (dist.world_size > 1 or config.compile):
            # DDP's bucketed all-reduce needs its own capture recipe; torch.compile's "reduce-overhead"
            # mode has its own graphs.
            say(f"CUDA graphs off: not combined with {'DDP' if dist.world_size > 1 else 'torch.compile'}")
            graphs = False
        return cls(cuda, config.amp and cuda, config.channels_last and cuda, graphs)

    def applied(self, config: TrainConfig, device: torch.device, dist: _Dist) -> dict[str, Any]:
        """The speed options in effect (``config.json``'s ``applied``; its ``config`` keeps what was asked,
        so a resume on another device compares like with like): no bf16 or CUDA graphs on a CPU run."""
        return {"device": str(device), "processes": dist.world_size, "amp": self.amp,
                "channels_last": self.channels_last, "cuda_graphs": self.graphs,
                "compile": bool(config.compile)}


@dataclass
class _Progress:
    """Where the run stands: the next epoch, the best validation loss so far and the history."""

    start_epoch: int = 0
    best: float = math.inf
    best_epoch: int = 0
    bad: int = 0
    history: list[dict[str, Any]] = field(default_factory=list)
    # A step checkpoint inside epoch ``start_epoch``: the optimizer steps done and their loss sums.
    start_step: int = 0
    step_sums: torch.Tensor | None = None

    def record(self, val_loss: float, epoch: int) -> bool:
        """Count epoch ``epoch`` (1-based) for early stopping; whether it improved on the best."""
        if val_loss < self.best:
            self.best, self.best_epoch, self.bad = val_loss, epoch, 0
            return True
        self.bad += 1
        return False


def _place(config: TrainConfig) -> tuple[torch.device, _Dist]:
    """The device of this rank and the DDP layout (``torchrun`` sets ``WORLD_SIZE``)."""
    device = get_device(config.device)
    dist = _Dist.from_env(device)
    if dist.world_size > 1 and device.type == "cuda":
        device = torch.device("cuda", dist.local_rank)
        torch.cuda.set_device(device)
    return device, dist


def _bind_store(config: TrainConfig, store: Any) -> TrainConfig:
    """A copy of ``config`` with the store's ROI size and domain (the caller's config is not changed)."""
    domain = str(getattr(store, "domain", None) or dict(store.attrs).get("domain", "unknown"))
    return dataclasses.replace(config, roi_cells=int(store.roi_cells), domain=domain)


def _finished(prior: dict[str, Any], config: TrainConfig) -> bool:
    # "done" means the epoch limit was reached: a larger --epochs extends the run; early stopping is final.
    return prior.get("status") == "early-stopped" or (
        prior.get("status") == "done" and int(prior.get("epoch", 0)) >= config.epochs)


def _open_splits(store: Any, config: TrainConfig, device: torch.device, norm: Normalization,
                 say: Callable[[str], None]):
    train_split = open_split(store, "train", inputs=config.inputs, device=device, norm=norm,
                             mode=config.data_mode)
    val_split = open_split(store, "val", inputs=config.inputs, device=device, norm=norm,
                           mode=config.data_mode)
    if len(val_split) == 0:
        say(f"{config.data}: no validation samples; early stopping watches the training split")
        val_split = train_split
    return train_split, val_split


def _build(config: TrainConfig, device: torch.device, modes: _Modes):
    """The model, AdamW and the plateau scheduler of the config."""
    model = build_run_model(config).to(device)
    if modes.channels_last:
        model = model.to(memory_format=torch.channels_last)
    # The fused CUDA kernel updates every parameter in a few launches instead of several per tensor.
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay,
                            fused=True if device.type == "cuda" else None, capturable=modes.graphs)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, mode="min", factor=config.plateau_factor,
                                                       patience=config.plateau_patience, min_lr=config.min_lr)
    return model, opt, sched


def _resume(run: Path, model, opt, sched, *, device: torch.device, modes: _Modes,
            say: Callable[[str], None]) -> _Progress:
    """Load the run folder's training state into model, optimizer and scheduler, if it has one."""
    progress = _Progress()
    state = load_training_state(run, map_location=device)
    if state is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        sched.load_state_dict(state["scheduler"])
        _set_rng_state(state["rng"])
        progress = _Progress(int(state["epoch"]), float(state["best_val_loss"]), int(state["best_epoch"]),
                             int(state["bad_epochs"]), read_history(run)[:int(state["epoch"])])
        where = f"after epoch {progress.start_epoch}"
        if int(state.get("step", 0)):
            progress.start_step = int(state["step"])
            progress.step_sums = state["sums"].to(device)
            where = f"in epoch {progress.start_epoch + 1} after step {progress.start_step}"
        say(f"{run}: resuming {where} (best {progress.best:.5f} at epoch {progress.best_epoch})")
    if modes.cuda or state is not None:
        # A loaded state brings its own flags and learning-rate type (it may come from the other mode).
        _optimizer_mode(opt, device=device, capturable=modes.graphs)
    return progress


def _step_functions(model, opt, config: TrainConfig, norm: Normalization, *, device: torch.device,
                    dist: _Dist, modes: _Modes, say: Callable[[str], None]):
    """The network the step runs (DDP, compiled), the eager step and its CUDA graph (or None)."""
    net: torch.nn.Module = model
    has_aux = callable(getattr(model, "auxiliary_loss", None))
    if dist.world_size > 1:
        net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if modes.cuda else None, find_unused_parameters=has_aux)
    if config.compile:
        net = torch.compile(net, mode=None if config.compile_mode == "default" else config.compile_mode)
    step_fn = _make_step(net, model, opt, amp=modes.amp, channels_last=modes.channels_last, tau_n=norm.tau_n,
                         lambda_v=config.lambda_v, autocast_cache=not modes.graphs)
    graphed = (CapturedStep(step_fn, before_capture=lambda: opt.zero_grad(set_to_none=True), log=say)
               if modes.graphs else None)
    return net, step_fn, graphed


@dataclass
class _EpochSums:
    sums: torch.Tensor  # [total, terrain, volume, auxiliary] summed over steps
    steps: int
    seen: int
    aborted: bool  # the time budget ran out mid-epoch


def _train_epoch(net, train_split, step_fn, graphed: CapturedStep | None, *, epoch: int, config: TrainConfig,
                 device: torch.device, dist: _Dist, show: bool, t_start: float,
                 say: Callable[[str], None], progress: _Progress,
                 checkpoint: Callable[[int, _EpochSums], None]) -> _EpochSums:
    """One pass over the epoch's balanced order (this rank's share).

    Resumed from a step checkpoint of this epoch (``progress.start_step``), the epoch's batches are
    drawn again from its seeded order and the steps already done are skipped, so the remaining steps
    see the same batches as an uninterrupted run. ``checkpoint(step, sums)`` saves the resume state
    every ``config.checkpoint_every`` steps and when the time budget stops the epoch.
    """
    from wam.progress import progress_bar

    budget = config.time_budget_s
    rng = np.random.default_rng([config.seed, epoch])
    order = train_split.epoch_order(rng=rng, balanced=config.balanced)
    order = shard_indices(order, rank=dist.rank, world_size=dist.world_size)
    drop_last = len(order) >= config.batch_size
    steps = len(order) // config.batch_size if drop_last else math.ceil(len(order) / config.batch_size)
    net.train()
    out = _EpochSums(torch.zeros(4, device=device), steps, 0, False)
    skip = progress.start_step if progress.start_epoch == epoch else 0
    if skip:  # the loss sums of the steps done; ``seen`` (the throughput) counts this call's steps only
        out.sums += progress.step_sums
    every = config.checkpoint_every
    bar = progress_bar(total=steps, initial=skip, desc=f"epoch {epoch + 1}/{config.epochs}", disable=not show,
                       leave=False, unit="step")
    for step, batch in enumerate(train_split.batches(order, batch_size=config.batch_size,
                                                     drop_last=drop_last, rng=rng)):
        if step < skip:
            continue
        tensors = (batch.x, batch.delta_h, batch.valid, batch.volume, batch.volume_valid)
        # A graph needs the same shapes every step: epochs without drop_last run eagerly.
        captured_before = graphed is not None and graphed.captured
        out.sums += graphed(*tensors) if graphed is not None and drop_last else step_fn(*tensors)
        if graphed is not None and graphed.captured and not captured_before:
            say(f"CUDA graph: training step captured after {graphed.warmup} eager steps")
        out.seen += len(batch.index)
        bar.update(1)
        if show and step % 50 == 0:
            bar.set_postfix(loss=f"{out.sums[0].item() / (step + 1):.4f}")
        # A hard stop inside an epoch keeps a time-boxed command from being killed mid-save. After the
        # epoch's last step there is nothing left to cut: the complete epoch is validated and saved.
        if budget is not None and step % 50 == 49 and step + 1 < steps and _any_rank(
                time.perf_counter() - t_start > budget, dist, device):
            out.aborted = True
            if every:
                checkpoint(step + 1, out)
            break
        if every and (step + 1) % every == 0 and step + 1 < steps:  # the epoch's end saves anyway
            checkpoint(step + 1, out)
    bar.close()
    return out


def _history_row(epoch: int, opt, tr: list[float], val: dict[str, float], *, samples_per_s: float,
                 epoch_s: float, elapsed_s: float) -> dict[str, Any]:
    return {"epoch": epoch + 1, "lr": float(opt.param_groups[0]["lr"]), "train_loss": tr[0],
            "train_terrain_loss": tr[1], "train_volume_loss": tr[2], "train_aux_loss": tr[3],
            "val_loss": val["loss"], "val_terrain_loss": val["terrain_loss"],
            "val_volume_loss": val["volume_loss"], "val_terrain_mae_m": val["terrain_mae_m"],
            "val_changed_mae_m": val["changed_mae_m"], "val_changed_iou": val["changed_iou"],
            "val_volume_mae_m3": val["volume_mae_m3"], "samples_per_s": samples_per_s, "epoch_s": epoch_s,
            "elapsed_s": elapsed_s}


def _epoch_line(row: dict[str, Any], epochs: int, *, improved: bool) -> str:
    return (f"epoch {row['epoch']:3d}/{epochs} train {row['train_loss']:.4f} val {row['val_loss']:.4f} "
            f"terrain MAE {row['val_terrain_mae_m'] * 1e3:.2f} mm "
            f"changed MAE {row['val_changed_mae_m'] * 1e3:.2f} mm "
            f"IoU {row['val_changed_iou']:.3f} vol MAE {row['val_volume_mae_m3']:.3f} m3 "
            f"lr {row['lr']:.2e} {row['samples_per_s']:.0f} samples/s{' *' if improved else ''}")


def _save_step(run: Path, model, opt, sched, progress: _Progress, *, epoch: int, step: int,
               sums: _EpochSums) -> None:
    """The resume state after ``step`` optimizer steps of epoch ``epoch`` (0-based); history is unchanged."""
    save_training_state({"model": model.state_dict(), "optimizer": opt.state_dict(),
                         "scheduler": sched.state_dict(), "rng": _rng_state(), "epoch": epoch,
                         "step": step, "sums": sums.sums.detach().cpu(),
                         "best_val_loss": progress.best, "best_epoch": progress.best_epoch,
                         "bad_epochs": progress.bad}, run)


def _save_epoch(run: Path, config: TrainConfig, model, opt, sched, progress: _Progress, *, epoch: int,
                improved: bool, status: str, n_params: int, applied: dict[str, Any]) -> None:
    """The run folder after epoch ``epoch`` (0-based): weights if best, resume state, history, config."""
    if improved:
        save_weights(model, run / WEIGHTS)
    save_training_state({"model": model.state_dict(), "optimizer": opt.state_dict(),
                         "scheduler": sched.state_dict(), "rng": _rng_state(), "epoch": epoch + 1,
                         "best_val_loss": progress.best, "best_epoch": progress.best_epoch,
                         "bad_epochs": progress.bad}, run)
    save_history(progress.history, run / HISTORY)
    finished = status == "early-stopped" or epoch + 1 >= config.epochs
    config.save(run / CONFIG, extra={
        "status": status if finished else "running", "epoch": epoch + 1, "best_epoch": progress.best_epoch,
        "best_val_loss": progress.best, "parameters": n_params, "applied": applied})


def _picture_epoch(events: EpochEvents, model, config: TrainConfig, norm: Normalization, store: Any, *,
                   device: torch.device, epoch: int) -> None:
    """The model's predictions on two validation samples (train ones without a val split) as an image."""
    split = "val" if len(store.split_indices("val")) else "train"
    predictor = WorldModel(unwrap_model(model), config, norm, device=device, cuda_graphs=False)
    events.image(f"{split}/prediction", prediction_tiles(predictor, store, split, samples=2), epoch)


def train(config: TrainConfig, *, out: str | os.PathLike, store: Any = None, progress: bool = True,
          log: Callable[[str], None] | None = print) -> TrainResult:
    """Train (or resume) a world model into the run folder ``out``.

    Args:
        config: The run's settings; ``config.data`` is the store path. Not modified: the run's
            config (with the store's ROI size and domain) is saved in ``out``.
        out: Run folder; created, or resumed when it holds a run with the same settings.
        store: An already open ``SampleStore`` (default: open ``config.data``).
        progress: Report progress (a bar on a terminal, else a line with rate and ETA; rank 0 only).
        log: Receives the per-epoch line (None: silent).

    Raises:
        InputError: Bad settings, an empty training split, or a run folder of another config.
    """
    t_start = time.perf_counter()
    device, dist = _place(config)
    say = (log or _silent) if dist.main else _silent
    store = store if store is not None else _open_store(config.data)
    config = _bind_store(config, store)
    if len(np.asarray(store.split_indices("train"))) == 0:
        raise InputError(f"{config.data or store.path}: the train split is empty")
    norm = Normalization.from_store(store)
    run = Path(out)
    prior = _check_resume(run, config)
    if _finished(prior, config):
        history = read_history(run)
        say(f"{run}: already finished ({prior['status']}, {len(history)} epochs)")
        return TrainResult(run, "already-finished", len(history), 0, int(prior.get("best_epoch", 0)),
                           float(prior.get("best_val_loss", math.nan)), history)
    # Started first: a missing wandb package is one line before anything is trained.
    wandb_run = None
    if dist.main and config.wandb != "off":
        wandb_run = start_wandb(run, config.wandb, config.to_dict())
    if dist.main:
        run.mkdir(parents=True, exist_ok=True)

    torch.manual_seed(config.seed)
    modes = _Modes.of(config, device, dist, say)
    train_split, val_split = _open_splits(store, config, device, norm, say)
    model, opt, sched = _build(config, device, modes)
    state = _resume(run, model, opt, sched, device=device, modes=modes, say=say)
    if dist.main:
        save_json(norm.to_dict(), run / NORM)
    net, step_fn, graphed = _step_functions(model, opt, config, norm, device=device, dist=dist, modes=modes,
                                            say=say)
    n_params = sum(p.numel() for p in model.parameters())
    say(f"train {config.model} inputs={config.inputs} roi={config.roi_cells} on {device}: "
        f"{len(train_split)} train / {len(val_split)} val samples "
        f"({type(train_split).__name__}), {n_params / 1e6:.2f} M parameters")

    show = progress and dist.main
    status = "done"
    history = state.history
    epoch_estimate = float(history[-1]["epoch_s"]) if history and "epoch_s" in history[-1] else None
    budget = config.time_budget_s
    epochs_this_call = 0
    events = EpochEvents(run, wandb_run=wandb_run) if dist.main else None
    for epoch in range(state.start_epoch, config.epochs):
        elapsed = time.perf_counter() - t_start
        if budget is not None and _any_rank(epoch_estimate is not None and elapsed + epoch_estimate > budget,
                                            dist, device):
            status = "time-budget"
            break
        t_epoch = time.perf_counter()

        def checkpoint(step: int, sums: _EpochSums, epoch: int = epoch) -> None:
            if dist.main:
                _save_step(run, model, opt, sched, state, epoch=epoch, step=step, sums=sums)

        sums = _train_epoch(net, train_split, step_fn, graphed, epoch=epoch, config=config, device=device,
                            dist=dist, show=show, t_start=t_start, say=say, progress=state,
                            checkpoint=checkpoint)
        if sums.aborted:
            status = "time-budget"
            again = "continue from this step" if config.checkpoint_every else "redo this epoch"
            say(f"epoch {epoch + 1}: time budget reached mid-epoch; resuming will {again}")
            break
        if modes.cuda:
            torch.cuda.synchronize(device)
        train_s = time.perf_counter() - t_epoch
        if dist.world_size > 1:
            # The logged training loss is the global batch's (the mean over ranks), not rank 0's share.
            import torch.distributed as tdist

            tdist.all_reduce(sums.sums)
            sums.sums /= dist.world_size
        tr = (sums.sums / max(sums.steps, 1)).tolist()
        val = evaluate_split(model, val_split, norm=norm, amp=modes.amp, channels_last=modes.channels_last,
                             lambda_v=config.lambda_v, batch_size=max(256, config.batch_size))
        sched.step(val["loss"])
        improved = state.record(val["loss"], epoch + 1)
        epoch_estimate = epoch_s = time.perf_counter() - t_epoch
        rate = sums.seen * dist.world_size / max(train_s, 1e-9)
        row = _history_row(epoch, opt, tr, val, samples_per_s=rate, epoch_s=epoch_s,
                           elapsed_s=time.perf_counter() - t_start)
        history.append(row)
        epochs_this_call += 1
        stop = state.bad >= config.early_stop_patience
        if stop:
            status = "early-stopped"
        if dist.main:
            _save_epoch(run, config, model, opt, sched, state, epoch=epoch, improved=improved, status=status,
                        n_params=n_params, applied=modes.applied(config, device, dist))
            events.write(row)
            if events.enabled:
                _picture_epoch(events, model, config, norm, store, device=device, epoch=epoch + 1)
        say(_epoch_line(row, config.epochs, improved=improved))
        if stop:
            break
    if dist.main:
        events.close()
    if dist.main and status == "time-budget":
        config.save(run / CONFIG, extra={"status": status, "epoch": len(history),
                                         "best_epoch": state.best_epoch, "best_val_loss": state.best,
                                         "parameters": n_params,
                                         "applied": modes.applied(config, device, dist)})
    if dist.world_size > 1:
        import torch.distributed as tdist

        tdist.barrier()
    say(f"{run}: {status} after {len(history)} epochs (best val loss {state.best:.5f} at epoch "
        f"{state.best_epoch})")
    return TrainResult(run, status, len(history), epochs_this_call, state.best_epoch, state.best, history)


def training_throughput(model_name: str = "dignet-l", *, device: str = "auto", batch_size: int = 32,
                        roi_cells: int = 50, in_channels: int = 6, steps: int = 200, warmup: int = 30,
                        n_samples: int = 8192, amp: bool = True, channels_last: bool = False,
                        cuda_graphs: bool = False, compile: bool = False, compile_mode: str = "default",
                        seed: int = 0) -> dict[str, Any]:
    """Training samples/s of a full step (gather, forward, loss, backward, AdamW) on resident data.

    The data are ``n_samples`` random normalized samples held on the device, gathered by random index
    exactly as :class:`~wam.datasets.torch_dataset.ResidentSplit` does, so the figure is the model's
    and the optimizer's, not the input pipeline's. The step is the trainer's own (:func:`_make_step`);
    with ``cuda_graphs`` on CUDA it is captured as the trainer captures it (:class:`CapturedStep`),
    the gather staying outside the graph as in training. ``cuda_graphs`` is ignored on the CPU.

    Returns:
        ``samples_per_s``, ``step_ms``, ``warmup_s``, ``batch_size``, ``roi_cells``, ``steps``,
        ``cuda_graphs`` (whether the timed steps replayed a graph) and ``graph_failure`` (why not,
        or None).
    """
    from wam.train.models import build_model

    dev = get_device(device)
    cuda = dev.type == "cuda"
    if cuda:
        torch.backends.cudnn.benchmark = True
    graphs = bool(cuda_graphs) and cuda and not compile
    gen = torch.Generator().manual_seed(seed)
    dtype = torch.bfloat16 if cuda else torch.float32
    x_all = torch.randn((n_samples, in_channels, roi_cells, roi_cells), generator=gen).to(dev, dtype)
    dh_all = (0.3 * torch.randn((n_samples, roi_cells, roi_cells), generator=gen)).to(dev)
    valid_all = (torch.rand((n_samples, roi_cells, roi_cells), generator=gen) > 0.05).to(dev)
    vol_all = torch.rand((n_samples,), generator=gen).to(dev)
    vv_all = torch.ones((n_samples,), dtype=torch.bool, device=dev)
    model = build_model(model_name, in_channels=in_channels).to(dev)
    if channels_last and cuda:
        model = model.to(memory_format=torch.channels_last)
    net = torch.compile(model, mode=None if compile_mode == "default" else compile_mode) if compile else model
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, fused=True if cuda else None, capturable=graphs)
    if cuda:
        _optimizer_mode(opt, device=dev, capturable=graphs)
    model.train()
    step_fn = _make_step(net, model, opt, amp=amp and cuda, channels_last=channels_last and cuda,
                         tau_n=0.1, lambda_v=1.0, autocast_cache=not graphs)
    graphed = (CapturedStep(step_fn, before_capture=lambda: opt.zero_grad(set_to_none=True),
                            log=lambda _s: None) if graphs else None)
    runner = graphed if graphed is not None else step_fn

    def step() -> None:
        idx = torch.randint(0, n_samples, (batch_size,), device=dev)
        runner(x_all[idx].float(), dh_all[idx], valid_all[idx], vol_all[idx], vv_all[idx])

    t0 = time.perf_counter()
    for _ in range(max(warmup, graphed.warmup + 1 if graphed is not None else 0)):
        step()
    if cuda:
        torch.cuda.synchronize(dev)
    warm_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if cuda:
        torch.cuda.synchronize(dev)
    dt = time.perf_counter() - t0
    failure = None
    if cuda_graphs and not graphs:
        failure = "torch.compile" if cuda and compile else "CUDA graphs need a CUDA device"
    elif graphed is not None:
        failure = graphed.failure
    return {"samples_per_s": steps * batch_size / dt, "step_ms": 1e3 * dt / steps, "warmup_s": warm_s,
            "batch_size": batch_size, "roi_cells": roi_cells, "steps": steps,
            "cuda_graphs": bool(graphed is not None and graphed.captured), "graph_failure": failure}
