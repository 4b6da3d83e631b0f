"""TensorBoard events of a run: one point per epoch for the losses, metrics, learning rate, throughput."""

from __future__ import annotations

import numpy as np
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


def test_each_epoch_adds_a_prediction_image(tiny_store, tmp_path):
    import io

    from matplotlib import image as mpimg
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = TrainConfig(data=str(tiny_store.path), model="unet", device="cpu", epochs=2, batch_size=8,
                      extra={"model_options": {"widths": [8, 16]}})
    train(cfg, out=tmp_path / "run", log=None)
    acc = EventAccumulator(str(tmp_path / "run" / EVENTS_DIR), size_guidance={"images": 0})
    acc.Reload()
    images = acc.Images("val/prediction")
    assert [e.step for e in images] == [1, 2]
    r, px = tiny_store.roi_cells, 4
    for event in images:
        assert (event.height, event.width) == (2 * r * px, 4 * r * px)  # two samples, four panels
        rgb = mpimg.imread(io.BytesIO(event.encoded_image_string), format="png")
        assert rgb.shape[:2] == (event.height, event.width) and rgb[..., :3].max() > 0
    # The model changes between epochs, so does its predicted panel (the third quarter of the width).
    first, second = (mpimg.imread(io.BytesIO(e.encoded_image_string), format="png") for e in images)
    w = 4 * r * px // 4
    assert not np.array_equal(first[:, 2 * w:3 * w], second[:, 2 * w:3 * w])
    assert np.array_equal(first[:, w:2 * w], second[:, w:2 * w])  # the truth panel does not


def test_wandb_offline_logs_each_epoch_into_the_run_folder(tiny_store, tmp_path):
    pytest.importorskip("wandb")
    cfg = TrainConfig(data=str(tiny_store.path), model="unet", device="cpu", epochs=2, batch_size=8,
                      wandb="offline", extra={"model_options": {"widths": [8, 16]}})
    result = train(cfg, out=tmp_path / "run", log=None)
    [log] = (tmp_path / "run" / "wandb").glob("offline-run-*/run-*.wandb")
    data = log.read_bytes()  # the run's records (protobuf): the metric names and the images
    for tag in (b"train/loss", b"val/loss", b"optim/lr", b"val/prediction"):
        assert tag in data, tag
    assert result.status == "done"
