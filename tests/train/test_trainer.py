"""The shared trainer on tiny real stores: it learns, it resumes exactly, it honours its time budget."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from wam.errors import InputError
from wam.train.checkpoint import load_training_state, read_history
from wam.train.config import TrainConfig
from wam.train.trainer import train, training_throughput

TINY = {"model": "unet", "extra": {"model_options": {"widths": [8, 16]}}, "device": "cpu"}


def config(store, **kw) -> TrainConfig:
    return TrainConfig(data=str(store.path), **{**TINY, **kw})


def test_tiny_model_overfits_a_tiny_store(store_factory, tmp_path):
    store = store_factory("of", episodes=2, per_episode=4, splits=["train", "val"])
    result = train(config(store, epochs=60, batch_size=4, lr=3e-3, early_stop_patience=1000),
                   out=tmp_path / "run", log=None)
    first, last = result.history[0]["train_loss"], result.history[-1]["train_loss"]
    assert result.status == "done" and result.epochs_completed == 60
    assert last < first / 8, (first, last)
    # The terrain term itself is learned, not only the volume head.
    assert result.history[-1]["train_terrain_loss"] < result.history[0]["train_terrain_loss"] / 4


def test_resume_continues_from_the_saved_epoch_and_matches_an_uninterrupted_run(tiny_store, tmp_path):
    train(config(tiny_store, epochs=4, batch_size=8), out=tmp_path / "a", log=None)
    part = train(config(tiny_store, epochs=2, batch_size=8), out=tmp_path / "b", log=None)
    assert part.epochs_completed == 2
    assert load_training_state(tmp_path / "b")["epoch"] == 2
    lines = []
    resumed = train(config(tiny_store, epochs=4, batch_size=8), out=tmp_path / "b", log=lines.append)
    assert any("resuming after epoch 2" in s for s in lines)
    assert resumed.epochs_this_call == 2 and resumed.epochs_completed == 4
    a, b = read_history(tmp_path / "a"), read_history(tmp_path / "b")
    assert [r["epoch"] for r in b] == [1, 2, 3, 4]
    for ra, rb in zip(a, b, strict=True):
        assert rb["val_loss"] == pytest.approx(ra["val_loss"], rel=1e-5, abs=1e-7)
        assert rb["train_loss"] == pytest.approx(ra["train_loss"], rel=1e-5, abs=1e-7)
    sa = load_training_state(tmp_path / "a")["model"]
    sb = load_training_state(tmp_path / "b")["model"]
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-5, atol=1e-6)
    # A finished run is not retrained.
    again = train(config(tiny_store, epochs=4, batch_size=8), out=tmp_path / "b", log=None)
    assert again.status == "already-finished" and again.epochs_this_call == 0


def test_time_budget_stops_resumably(tiny_store, tmp_path):
    cut = train(config(tiny_store, epochs=5, batch_size=8, time_budget_s=0.0), out=tmp_path / "r", log=None)
    # A fresh run's first epoch has no length estimate, so it runs; then the budget stops it.
    assert cut.status == "time-budget" and cut.epochs_completed == 1
    done = train(config(tiny_store, epochs=5, batch_size=8), out=tmp_path / "r", log=None)
    assert done.status == "done" and done.epochs_completed == 5 and done.epochs_this_call == 4


def test_a_budget_that_runs_out_records_time_budget(store_factory, tmp_path):
    # 100 train samples: 50 steps an epoch at batch 2 (the budget is looked at every 50 steps), 100 at 1.
    store = store_factory("tb", episodes=12, per_episode=10, splits=["train"] * 10 + ["val", "test"])
    # Out of time at the epoch's last step: the complete epoch is kept, and the run stops after it.
    run = tmp_path / "whole"
    cut = train(config(store, epochs=3, batch_size=2, time_budget_s=0.0), out=run, log=None)
    assert cut.status == "time-budget" and cut.epochs_completed == 1 and len(read_history(run)) == 1
    assert json.loads((run / "config.json").read_text())["status"] == "time-budget"
    # Out of time mid-epoch before any epoch completed: nothing kept, and still a time-budget stop.
    run = tmp_path / "part"
    cut = train(config(store, epochs=3, batch_size=1, time_budget_s=0.0), out=run, log=None)
    assert cut.status == "time-budget" and cut.epochs_completed == 0
    assert json.loads((run / "config.json").read_text())["status"] == "time-budget"


def test_step_checkpoints_resume_mid_epoch_and_match_an_uninterrupted_run(store_factory, tmp_path):
    # 9 train episodes of 6 samples at batch 1: 54 steps an epoch, so the budget check at step 50 cuts it.
    store = store_factory("steps", episodes=10, splits=["train"] * 9 + ["val"])
    settings = {"epochs": 2, "batch_size": 1, "checkpoint_every": 7}
    whole = train(config(store, **settings), out=tmp_path / "a", log=None)
    lines = []
    cut = train(config(store, **settings, time_budget_s=0.0), out=tmp_path / "b", log=lines.append)
    state = load_training_state(tmp_path / "b")
    assert cut.status == "time-budget" and cut.epochs_completed == 0
    assert state["epoch"] == 0 and state["step"] == 50
    assert any("resuming will continue from this step" in line for line in lines)
    lines = []
    done = train(config(store, **settings), out=tmp_path / "b", log=lines.append)
    assert any("resuming in epoch 1 after step 50" in line for line in lines)
    assert done.status == "done" and done.epochs_completed == 2
    for ra, rb in zip(whole.history, done.history, strict=True):
        assert rb["train_loss"] == pytest.approx(ra["train_loss"], rel=1e-5, abs=1e-7)
        assert rb["val_loss"] == pytest.approx(ra["val_loss"], rel=1e-5, abs=1e-7)
    sa, sb = load_training_state(tmp_path / "a")["model"], load_training_state(tmp_path / "b")["model"]
    for k in sa:
        torch.testing.assert_close(sa[k], sb[k], rtol=1e-5, atol=1e-6)
    assert "step" not in load_training_state(tmp_path / "b")  # a finished epoch's state


def test_step_checkpoints_are_written_every_n_steps(store_factory, tmp_path, monkeypatch):
    import wam.train.trainer as trainer

    saved = []
    real = trainer.save_training_state

    def spy(state, run):  # records what reaches the disk, then writes it
        saved.append((state["epoch"], state.get("step")))
        real(state, run)

    monkeypatch.setattr(trainer, "save_training_state", spy)
    store = store_factory("every", episodes=5, splits=["train"] * 4 + ["val"])  # 24 steps at batch 1
    train(config(store, epochs=1, batch_size=1, checkpoint_every=10), out=tmp_path / "r", log=None)
    assert saved == [(0, 10), (0, 20), (1, None)]


def test_early_stopping_on_validation_loss(tiny_store, tmp_path):
    # lr 0: nothing improves after the first epoch, so patience 2 stops at epoch 3.
    result = train(config(tiny_store, epochs=20, batch_size=8, lr=0.0, early_stop_patience=2),
                   out=tmp_path / "es", log=None)
    assert result.status == "early-stopped" and result.epochs_completed == 3 and result.best_epoch == 1


def test_a_run_folder_of_other_settings_is_refused(tiny_store, tmp_path):
    train(config(tiny_store, epochs=1, batch_size=8), out=tmp_path / "x", log=None)
    with pytest.raises(InputError, match="different settings"):
        train(config(tiny_store, epochs=1, batch_size=8, lr=5e-4), out=tmp_path / "x", log=None)


def test_empty_train_split_is_an_input_error(store_factory, tmp_path):
    store = store_factory("nt", episodes=2, per_episode=2, splits=["val", "test"])
    with pytest.raises(InputError, match="train split is empty"):
        train(config(store, epochs=1), out=tmp_path / "e", log=None)


def test_input_subset_trains_a_model_with_fewer_channels(tiny_store, tmp_path):
    result = train(config(tiny_store, epochs=1, batch_size=8, inputs="H+A"), out=tmp_path / "ha", log=None)
    state = load_training_state(tmp_path / "ha")["model"]
    first_conv = next(v for k, v in state.items() if v.ndim == 4)
    assert first_conv.shape[1] == 3 and np.isfinite(result.best_val_loss)


def test_training_throughput_reports_samples_per_second():
    r = training_throughput("unet", device="cpu", batch_size=4, roi_cells=16, steps=3, warmup=1, n_samples=16)
    assert r["samples_per_s"] > 0 and r["step_ms"] > 0


@pytest.mark.gpu
def test_dignet_l_training_and_inference_capture_cuda_graphs():
    # The speed targets (10,000 samples/s, 1 ms) are figures of `wam bench train` / `wam bench infer`,
    # not of a test; this checks that both graph paths the figures come from really capture.
    if not torch.cuda.is_available():
        pytest.skip("needs CUDA")
    from wam.train.latency import measure_latency_modes
    from wam.train.models import build_model

    graph = training_throughput("dignet-l", device="cuda", batch_size=32, steps=20, warmup=5,
                                cuda_graphs=True)
    lat = measure_latency_modes(build_model("dignet-l"), in_channels=6, roi_cells=50, device="cuda",
                                repeats=20)
    assert graph["cuda_graphs"], graph["graph_failure"]
    assert graph["samples_per_s"] > 0
    assert isinstance(lat["graph"], dict) and lat["graph"][5] > 0, lat["graph"]


def test_train_leaves_the_callers_config_alone(tiny_store, tmp_path):
    cfg = config(tiny_store, epochs=1, batch_size=8)
    before = TrainConfig(**vars(cfg))
    train(cfg, out=tmp_path / "run", log=None)
    assert cfg == before and cfg.roi_cells is None and cfg.domain is None
    saved, _ = TrainConfig.load(tmp_path / "run" / "config.json")
    assert saved.roi_cells == tiny_store.roi_cells
