"""TensorBoard events of a run: one point per epoch for the losses, metrics, learning rate, throughput."""

from __future__ import annotations

import pytest

from wam.train.config import TrainConfig
from wam.train.events import EVENTS_DIR
from wam.train.trainer import train

pytest.importorskip("tensorboard")


def test_a_run_writes_tensorboard_events_per_epoch_and_appends_on_resume(tiny_store, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def cfg(epochs):
        return TrainConfig(data=str(tiny_store.path), model="unet", device="cpu", epochs=epochs, batch_size=8,
                           extra={"model_options": {"widths": [8, 16]}})

    train(cfg(2), out=tmp_path / "run", log=None)
    result = train(cfg(3), out=tmp_path / "run", log=None)  # resumes for the third epoch
    acc = EventAccumulator(str(tmp_path / "run" / EVENTS_DIR))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    for tag in ("train/loss", "val/loss", "val/changed_iou", "optim/lr", "throughput/samples_per_s"):
        assert tag in tags, tag
    # The resumed run writes a second event file; files created in the same second may be read in
    # either order, and TensorBoard plots by step, so compare by step.
    loss = sorted((e.step, e.value) for e in acc.Scalars("val/loss"))
    assert [s for s, _ in loss] == [1, 2, 3]
    for (_, value), row in zip(loss, result.history, strict=True):
        assert value == pytest.approx(row["val_loss"], rel=1e-6)
