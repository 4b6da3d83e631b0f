"""Multi-process training under ``torchrun`` (2 CPU ranks, gloo) against the one-process run.

Two ranks of per-rank batch B take strided halves of the same epoch order, so each step's global
batch is the one-process run's batch of 2B: the same samples, the gradient averaged over ranks.
The U-Net normalizes per sample (GroupNorm), so the only difference is the loss's pixel-weighted
mean taken per rank and then averaged instead of pooled over the global batch; the stated tolerance
(2 % on the validation loss after two epochs) covers that and not a wrong shard.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wam.datasets.torch_dataset import shard_indices
from wam.train.checkpoint import read_history
from wam.train.config import TrainConfig
from wam.train.trainer import train

SRC = str(Path(__file__).resolve().parents[2] / "src")
PER_RANK_BATCH = 4
TOLERANCE = 0.02  # relative, on train and validation loss


def _torchrun(store, out: Path, *, epochs: int, extra: tuple[str, ...] = ()) -> str:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([SRC, os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "wam.cli.main", "train", "--data", str(store.path), "--out", str(out), "--model", "unet",
           "--device", "cpu", "--epochs", str(epochs), "--batch-size", str(PER_RANK_BATCH),
           "--data-mode", "resident", "--no-progress", *extra]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_shards_of_two_ranks_are_disjoint_halves_of_the_global_batches():
    order = np.random.default_rng(0).permutation(37)
    a, b = (shard_indices(order, rank=r, world_size=2) for r in (0, 1))
    assert len(a) == len(b) == 18 and not set(a) & set(b)
    # Step k of both ranks together is the one-process step k at twice the batch.
    for k in range(18 // PER_RANK_BATCH):
        step = slice(k * PER_RANK_BATCH, (k + 1) * PER_RANK_BATCH)
        assert set(a[step]) | set(b[step]) == set(order[2 * step.start:2 * step.stop])


def test_torchrun_two_ranks_match_one_process_write_once_and_resume(tiny_store, tmp_path):
    run = tmp_path / "ddp"
    # A zero time budget stops both ranks together after the first epoch (no length estimate before).
    first = _torchrun(tiny_store, run, epochs=2, extra=("--time-budget-s", "0"))
    # One process prints: one epoch line, one summary.
    assert sum(line.startswith("epoch ") for line in first.splitlines()) == 1, first
    assert first.count(": time-budget, 1 epochs") == 1, first
    resumed = _torchrun(tiny_store, run, epochs=2)
    assert resumed.count("resuming after epoch 1") == 1, resumed
    assert sum(line.startswith("epoch ") for line in resumed.splitlines()) == 1, resumed
    # Rank 0 alone wrote the run folder: one history row per epoch, one event file.
    ddp = read_history(run)
    assert [r["epoch"] for r in ddp] == [1, 2]
    assert len(list(run.glob("events*"))) <= 1

    one = train(TrainConfig(data=str(tiny_store.path), model="unet", device="cpu", epochs=2,
                            batch_size=2 * PER_RANK_BATCH, data_mode="resident"),
                out=tmp_path / "one", progress=False, log=None).history
    for rd, ro in zip(ddp, one, strict=True):
        assert rd["val_loss"] == pytest.approx(ro["val_loss"], rel=TOLERANCE), (rd, ro)
        assert rd["train_loss"] == pytest.approx(ro["train_loss"], rel=TOLERANCE), (rd, ro)
