"""wam export: ONNX world models and proposal denoisers checked against torch, and the onnxruntime
predictor in the planner (same decisions as torch on an episode)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

from wam.errors import InputError
from wam.export import MANIFEST, OPSET, WORLD_MODEL_ONNX, export, path_kind, tensorrt_missing
from wam.train.onnx_predictor import OnnxWorldModel, load_world_model

WIDTHS = [8, 16, 32, 64, 128]


def _world_model_run(tmp_path, store, *, model="unet", options=None):
    """A run folder as ``wam train`` leaves it (weights from the seed, the store's normalization)."""
    from wam.datasets.torch_dataset import Normalization
    from wam.train.checkpoint import build_run_model, save_json, save_weights
    from wam.train.config import TrainConfig

    run = tmp_path / "run"
    run.mkdir()
    config = TrainConfig(model=model, data=str(store.path), roi_cells=int(store.roi_cells), seed=3,
                         extra={"model_options": options if options is not None else {"widths": WIDTHS}})
    save_weights(build_run_model(config), run / "model.safetensors")
    config.save(run / "config.json")
    save_json(Normalization.from_store(store).to_dict(), run / "norm.json")
    return run


@pytest.fixture(scope="module")
def store50(tmp_path_factory):
    from wam.schemas.store import SampleStore
    from wam.schemas.synthetic import write_synthetic_store

    path = tmp_path_factory.mktemp("s50") / "store"
    write_synthetic_store(path, n_episodes=6, n=3, roi_cells=50)
    return SampleStore.open(path)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, store50):
    tmp = tmp_path_factory.mktemp("wm")
    run = _world_model_run(tmp, store50)
    manifest = export(run, fmt="onnx", out=tmp / "export", samples=8)
    return run, tmp / "export", manifest


def test_the_world_model_export_is_checked_on_real_samples(exported, store50):
    run, out, manifest = exported
    assert path_kind(run) == "world-model" and path_kind(out) == "export"
    assert (out / WORLD_MODEL_ONNX).is_file() and json.loads((out / MANIFEST).read_text()) == manifest
    assert manifest["opset"] == OPSET and manifest["inputs"]["x"] == ["batch", 6, 50, 50]
    check = manifest["check"]
    n_val = len(store50.split_indices("val"))
    assert check["samples"] == min(8, n_val) > 0 and check["store"] == str(store50.path)
    assert 0 <= check["max_abs_err_delta_h_n"] <= check["atol"] + 1e-3
    import onnx

    graph = onnx.load(str(out / WORLD_MODEL_ONNX)).graph
    assert graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"


def test_the_onnxruntime_predictor_matches_torch_at_any_batch(exported, store50):
    from wam.train.checkpoint import WorldModel

    run, out, _ = exported
    torch_wm, onnx_wm = WorldModel.load(run, device="cpu"), load_world_model(out)
    assert isinstance(onnx_wm, OnnxWorldModel) and onnx_wm.config.roi_cells == 50
    for idx in ([0], [1, 4, 7, 9, 12], list(range(len(store50)))):
        inputs = {k: store50.read(k, np.asarray(idx)) for k in ("height", "normals", "sweep", "dig_depth",
                                                                 "valid")}
        dh_t, vol_t = torch_wm.predict(inputs)
        dh_o, vol_o = onnx_wm.predict(inputs)
        assert dh_o.shape == (len(idx), 50, 50) and vol_o.shape == (len(idx),)
        assert np.array_equal(np.isnan(dh_o), np.isnan(dh_t))
        scale_h, scale_v = torch_wm.norm.s_h_m, torch_wm.norm.s_v_m3
        np.testing.assert_allclose(dh_o, dh_t, atol=1e-4 * scale_h, rtol=1e-4)
        np.testing.assert_allclose(vol_o, vol_t, atol=1e-4 * scale_v, rtol=1e-4)


def _small_env(max_scoops: int):
    """The smallest pile the generator accepts, on a validation configuration (never a test pile)."""
    from dataclasses import replace

    from wam.datagen.minslope import MATERIALS, MinSlopeEnv, validation_configurations

    pile, _, seed = validation_configurations(2)[0]
    env = MinSlopeEnv(replace(pile, volume_m3=500.0), MATERIALS[next(iter(MATERIALS))], seed=seed,
                      max_scoops=max_scoops)
    return env, seed


def test_an_episode_makes_the_same_decisions_with_torch_and_onnxruntime(exported):
    from wam.plan.closed_loop import run_episode
    from wam.plan.policies import make_policy

    run, out, _ = exported
    by_torch = make_policy("geometric-wm", world_model=str(run), device="cpu")
    by_onnx = make_policy("geometric-wm", world_model=str(out), device="cpu")
    assert isinstance(by_onnx.ranker.world_model, OnnxWorldModel)
    # Decision by decision on the same states: the same candidate, near-identical predictions.
    env, seed = _small_env(3)
    env.reset()
    previous = None
    for _ in range(3):
        a = by_torch.decide(env, episode_seed=seed, previous_action=previous)
        b = by_onnx.decide(env, episode_seed=seed, previous_action=previous)
        assert a.index == b.index and np.array_equal(a.action, b.action)
        np.testing.assert_allclose(b.predicted_volume_m3, a.predicted_volume_m3, rtol=1e-4, atol=1e-4)
        env.step(a.action)
        previous = a.action
    # And the whole (short) episode through the closed loop: the same scoops, the same terrain.
    results = []
    for policy in (by_torch, by_onnx):
        env, seed = _small_env(3)
        results.append(run_episode(env, policy, episode_seed=seed, progress=False))
    assert results[0].n_scoops == results[1].n_scoops == 3
    assert results[0].volumes_m3 == results[1].volumes_m3 and results[0].remaining == results[1].remaining


def test_the_proposal_denoiser_exports_and_matches_torch(tmp_path):
    from wam.plan.diffusion import DiffusionConfig, ProposalModel

    torch.manual_seed(0)
    model = ProposalModel(DiffusionConfig(hidden=32, terrain_dim=16, time_dim=16), device="cpu")
    torch.nn.init.normal_(model.net.out.weight, std=0.3)  # the untrained output layer is all zero
    model.save(tmp_path / "proposal")
    assert path_kind(tmp_path / "proposal") == "proposal"
    manifest = export(tmp_path / "proposal", fmt="onnx", out=tmp_path / "px", samples=50)
    assert manifest["kind"] == "proposal" and manifest["check"]["samples"] == 50
    assert manifest["check"]["max_abs_err_eps"] <= 1e-4
    import onnxruntime as ort

    session = ort.InferenceSession(str(tmp_path / "px" / manifest["files"]["onnx"]))
    rng = np.random.default_rng(1)
    feeds = {"x": rng.standard_normal((3, 7)).astype(np.float32), "k": np.array([0, 17, 49]),
             "height_m": rng.uniform(0, 4, (3, 60, 60)).astype(np.float32),
             "cond": rng.uniform(0, 1, (3, 2)).astype(np.float32)}
    (eps,) = session.run(None, feeds)
    with torch.inference_mode():
        ref = model.net(*(torch.from_numpy(v) for v in feeds.values())).numpy()
    np.testing.assert_allclose(eps, ref, atol=1e-4, rtol=1e-4)


def test_bad_paths_formats_and_folders_are_one_line_errors(tmp_path, exported, store50):
    run, _, _ = exported
    with pytest.raises(InputError, match="no such file"):
        export(tmp_path / "nope", fmt="onnx", out=tmp_path / "o")
    with pytest.raises(InputError, match="no 'hdf5' export"):
        export(run, fmt="hdf5", out=tmp_path / "o")
    with pytest.raises(InputError, match="store"):
        export(store50.path, fmt="onnx", out=tmp_path / "o")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "notes.txt").write_text("mine")
    with pytest.raises(InputError, match="not an export folder"):
        export(run, fmt="onnx", out=busy, samples=2)
    assert (busy / "notes.txt").read_text() == "mine"
    if tensorrt_missing():
        with pytest.raises(InputError, match="tensorrt: this machine lacks"):
            export(run, fmt="tensorrt", out=tmp_path / "trt")
        assert not (tmp_path / "trt").exists()


def test_the_cli_exports_and_names_what_tensorrt_lacks(exported, tmp_path, capsys):
    from wam.cli.main import main

    run, _, _ = exported
    assert main(["export", str(run), "--format", "onnx", "--out", str(tmp_path / "e"), "--samples", "4"]) == 0
    line = capsys.readouterr().out
    assert "opset 17" in line and "max |error|" in line
    assert OnnxWorldModel(tmp_path / "e").config.roi_cells == 50
    if tensorrt_missing():
        assert main(["export", str(run), "--format", "tensorrt", "--out", str(tmp_path / "t")]) == 1
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "tensorrt" in err and not (tmp_path / "t").exists()


def test_bench_infer_times_the_onnxruntime_backend(capsys):
    from wam.cli.main import main

    assert main(["bench", "infer", "--model", "dignet-s", "--device", "cpu", "--roi", "5", "--repeats", "2",
                 "--backend", "onnxruntime"]) == 0
    out = capsys.readouterr().out
    assert "onnxruntime: batch-1" in out and "batch-5" in out
