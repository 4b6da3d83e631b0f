"""Run folders: files, reloads to identical predictions, the WorldModel predictor in physical units."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from wam.datasets.torch_dataset import ResidentSplit
from wam.errors import InputError
from wam.train.checkpoint import WorldModel, load_checkpoint, read_history
from wam.train.config import TrainConfig
from wam.train.trainer import evaluate_split, train

TINY = {"model": "unet", "extra": {"model_options": {"widths": [8, 16]}}, "device": "cpu"}


def _train(tmp_path, store):
    cfg = TrainConfig(data=str(store.path), epochs=3, batch_size=8, **TINY)
    train(cfg, out=tmp_path / "run", log=None)
    return tmp_path / "run"


def test_run_folder_holds_everything(tiny_store, tmp_path):
    run = _train(tmp_path, tiny_store)
    for name in ("model.safetensors", "config.json", "norm.json", "history.csv", "optimizer.pt"):
        assert (run / name).is_file(), name
    body = json.loads((run / "config.json").read_text())
    assert body["status"] == "done" and body["config"]["roi_cells"] == 16
    assert body["config"]["data"] == str(tiny_store.path) and body["config"]["seed"] == 0
    # The config keeps what was asked (bf16 and CUDA graphs by default); ``applied`` what a CPU run did.
    assert body["config"]["amp"] and body["config"]["cuda_graphs"]
    assert body["applied"] == {"device": "cpu", "processes": 1, "amp": False, "channels_last": False,
                               "cuda_graphs": False, "compile": False}
    norm = json.loads((run / "norm.json").read_text())
    assert norm["s_H"] == pytest.approx(tiny_store.norm["s_H"]) and norm["tau_h_m"] == 0.05
    hist = read_history(run)
    assert [r["epoch"] for r in hist] == [1, 2, 3]
    assert {"val_terrain_mae_m", "val_changed_iou", "val_volume_mae_m3", "lr"} <= set(hist[0])


def test_checkpoint_reloads_to_identical_predictions(tiny_store, tmp_path):
    run = _train(tmp_path, tiny_store)
    model, config, norm = load_checkpoint(run)
    val = ResidentSplit(tiny_store, "val", inputs=config.inputs, norm=norm)
    # The saved weights are the best epoch's: their validation loss is the recorded one.
    hist = read_history(run)
    best = min(hist, key=lambda r: r["val_loss"])
    assert evaluate_split(model, val, norm=norm)["loss"] == pytest.approx(best["val_loss"], rel=1e-5)
    again, _, _ = load_checkpoint(run)
    with torch.no_grad():
        a = model(val.x)
        b = again(val.x)
    assert torch.equal(a[0], b[0]) and torch.equal(a[1], b[1])


def test_world_model_predicts_physical_units(tiny_store, tmp_path):
    run = _train(tmp_path, tiny_store)
    wm = WorldModel.load(run, "cpu")
    idx = tiny_store.split_indices("test")[:5]
    inputs = {k: tiny_store.read(k, idx) for k in ("height", "normals", "sweep", "dig_depth", "valid")}
    dh, vol = wm.predict(inputs)
    assert dh.shape == (5, 16, 16) and vol.shape == (5,) and (vol >= 0).all()
    valid = inputs["valid"].astype(bool)
    assert np.isnan(dh[~valid]).all() and np.isfinite(dh[valid]).all()
    # Same numbers as the network on the dataset's normalized inputs, scaled by s_H and s_V.
    test = ResidentSplit(tiny_store, "test", inputs=wm.config.inputs, norm=wm.norm)
    with torch.no_grad():
        dh_n, vol_n = wm.model(test.x[:5])
    np.testing.assert_allclose(dh[valid], (dh_n.numpy() * wm.norm.s_h_m)[valid], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(vol, vol_n.numpy() * wm.norm.s_v_m3, rtol=1e-5)
    # Buffers are reused; a single candidate (no batch axis) works too; repeated calls agree.
    _, vol2 = wm.predict(inputs)
    np.testing.assert_array_equal(vol, vol2)
    one_dh, one_vol = wm.predict({k: v[0] for k, v in inputs.items()})
    assert one_dh.shape == (1, 16, 16) and one_vol[0] == pytest.approx(vol[0], rel=1e-5)
    with pytest.raises(InputError, match="missing 'valid'"):
        wm.predict({k: v for k, v in inputs.items() if k != "valid"})


def test_not_a_run_folder(tmp_path):
    with pytest.raises(InputError, match="not a trained run folder"):
        load_checkpoint(tmp_path)
