"""CUDA-graph paths of the world model: the whole-step training capture and the graphed forward.

On the CPU these tests check the fallbacks (a capture that cannot happen runs the very same eager
step, logged once), the option plumbing (config, CLI, resume across modes) and that the CPU path is
unchanged. The ``gpu`` tests compare graph against eager on CUDA: predictions, a few training steps,
a trained loss trajectory with Terrain-JEPA's EMA hook inside the graph, and a resume across modes.
"""

from __future__ import annotations

import copy
import logging

import numpy as np
import pytest
import torch

from wam.cli.main import main as wam_main
from wam.datasets.torch_dataset import Normalization
from wam.train.checkpoint import GraphedForward, WorldModel, build_run_model
from wam.train.config import TrainConfig
from wam.train.trainer import CapturedStep, _make_step, _optimizer_mode, train

TINY = {"model": "unet", "extra": {"model_options": {"widths": [8, 16]}}}
# A small Terrain-JEPA: the EMA after-step hook is what a graph must carry along.
TINY_JEPA = {"model": "terrain-jepa", "extra": {"model_options": {
    "widths": [8, 16, 32, 64], "encoder_blocks": 1, "decoder_blocks": 1, "predictor_depth": 1,
    "predictor_heads": 2, "volume_hidden": 16}}}

cuda = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")


def _batch(n: int, r: int, *, seed: int, device: str = "cpu", channels: int = 6):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn((n, channels, r, r), generator=g)
    dh = 0.3 * torch.randn((n, r, r), generator=g)
    valid = torch.rand((n, r, r), generator=g) > 0.1
    vol = torch.rand((n,), generator=g)
    vv = torch.rand((n,), generator=g) > 0.2
    return tuple(t.to(device) for t in (x, dh, valid, vol, vv))


def _twin_steps(model_name: str, *, device: str, options: dict, steps: int, graphed: bool,
                amp: bool = False, capturable: bool | None = None):
    """Loss terms of ``steps`` optimizer steps of a freshly seeded model (graphed or eager).

    ``capturable``: the optimizer's graph mode (capturable AdamW, tensor learning rate); default on
    exactly when the step is graphed on CUDA, as in training.
    """
    cfg = TrainConfig(model=model_name, extra={"model_options": options}, seed=3)
    model = build_run_model(cfg).to(device).train()
    on_cuda = device.startswith("cuda")
    capturable = (graphed and on_cuda) if capturable is None else capturable
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, fused=True if on_cuda else None,
                            capturable=capturable)
    if on_cuda:
        _optimizer_mode(opt, device=torch.device(device), capturable=capturable)
    step = _make_step(model, model, opt, amp=amp, channels_last=False, tau_n=0.1, lambda_v=1.0,
                      autocast_cache=not graphed)
    messages: list[str] = []
    runner = (CapturedStep(step, before_capture=lambda: opt.zero_grad(set_to_none=True),
                           log=messages.append) if graphed else step)
    terms = [runner(*_batch(4, 16, seed=k, device=device)).clone() for k in range(steps)]
    return torch.stack(terms).cpu(), model, runner, messages


# --- CPU -----------------------------------------------------------------------------------------

def test_captured_step_on_cpu_runs_the_same_eager_step_and_says_why_once():
    opts = {"widths": [8, 16]}
    eager, eager_model, _, _ = _twin_steps("unet", device="cpu", options=opts, steps=6, graphed=False)
    graph, graph_model, runner, messages = _twin_steps("unet", device="cpu", options=opts, steps=6,
                                                       graphed=True)
    # The first capture attempt (after 3 warm-up steps) fails on the CPU; every step is eager and
    # exactly the step an eager run takes.
    assert not runner.captured and runner.eager_steps == 6 and runner.replays == 0
    assert len(messages) == 1 and "training eagerly" in messages[0] and runner.failure in messages[0]
    torch.testing.assert_close(graph, eager, rtol=0, atol=0)
    assert eager[-1, 0] != eager[0, 0]  # the steps did train
    for a, b in zip(eager_model.state_dict().values(), graph_model.state_dict().values(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_captured_step_runs_a_batch_of_another_shape_eagerly():
    calls = []

    def step(x):
        calls.append(tuple(x.shape))
        return x.sum()

    runner = CapturedStep(step, warmup=1, log=lambda _s: None)
    runner(torch.ones(4, 2))
    runner(torch.ones(4, 2))  # capture attempt: fails on the CPU, runs eagerly
    assert runner.failure is not None
    assert float(runner(torch.ones(3, 2))) == 6.0 and calls[-1] == (3, 2)


def test_graphed_forward_on_cpu_is_the_eager_forward(caplog):
    model = build_run_model(TrainConfig(**TINY)).eval()
    x = torch.randn(5, 6, 16, 16, generator=torch.Generator().manual_seed(0))
    graphed = GraphedForward(model)
    with caplog.at_level(logging.WARNING):
        dh, vol = graphed(x)
    with torch.no_grad():
        ref_dh, ref_vol = model(x)
    assert torch.equal(dh, ref_dh) and torch.equal(vol, ref_vol.reshape(-1))
    assert "CUDA device" in graphed.failure and graphed.captured_shapes == []
    assert not caplog.records  # not asking for the impossible is no warning


def test_world_model_cuda_graphs_flag_is_ignored_on_cpu(tiny_store):
    cfg = TrainConfig(**TINY, data=str(tiny_store.path))
    norm = Normalization.from_store(tiny_store)
    model = build_run_model(cfg)
    idx = tiny_store.split_indices("test")[:5]
    inputs = {k: tiny_store.read(k, idx) for k in ("height", "normals", "sweep", "dig_depth", "valid")}
    on = WorldModel(model, cfg, norm, device="cpu", cuda_graphs=True)
    off = WorldModel(copy.deepcopy(model), cfg, norm, device="cpu", cuda_graphs=False)
    assert on.graph_status == "eager" and off.graph_status == "eager"
    a, b = on.predict(inputs), off.predict(inputs)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_train_with_cuda_graphs_on_cpu_is_the_eager_run(tiny_store, tmp_path):
    runs = []
    for flag in (True, False):
        cfg = TrainConfig(data=str(tiny_store.path), device="cpu", epochs=2, batch_size=8, cuda_graphs=flag,
                          **TINY)
        lines: list[str] = []
        runs.append(train(cfg, out=tmp_path / f"g{flag}", log=lines.append).history)
        assert not any("CUDA graph" in s for s in lines)
    for a, b in zip(*runs, strict=True):
        assert a["train_loss"] == b["train_loss"] and a["val_loss"] == b["val_loss"]
        assert isinstance(a["lr"], float)


def test_config_graph_options_are_defaults_and_resumable():
    old = TrainConfig().to_dict()
    del old["cuda_graphs"]  # a config.json written before the option existed
    cfg = TrainConfig.from_dict(old)
    assert cfg.cuda_graphs is True and cfg.channels_last is False
    other = TrainConfig(cuda_graphs=False, channels_last=True)
    assert cfg.differences(other) == []
    assert TrainConfig(lr=5e-4).differences(cfg) == ["lr"]


def test_optimizer_state_of_graph_mode_resumes_in_eager_mode_on_cpu():
    # A state saved by a graph run has capturable/fused flags and a tensor lr; loaded on the CPU it
    # must become a plain AdamW that takes the same step as the run it came from.
    torch.manual_seed(0)
    model = torch.nn.Linear(4, 1)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-2)
    x = torch.randn(8, 4)
    for _ in range(2):
        opt.zero_grad()
        model(x).square().mean().backward()
        opt.step()
    state = copy.deepcopy(opt.state_dict())
    for group in state["param_groups"]:
        group.update(capturable=True, fused=True, lr=torch.tensor(group["lr"]))
    twin = copy.deepcopy(model)
    resumed = torch.optim.AdamW(twin.parameters(), lr=1e-2)
    resumed.load_state_dict(state)
    _optimizer_mode(resumed, device=torch.device("cpu"), capturable=False)
    group = resumed.param_groups[0]
    assert group["capturable"] is False and group["fused"] is None and isinstance(group["lr"], float)
    for m, o in ((model, opt), (twin, resumed)):
        o.zero_grad()
        m(x).square().mean().backward()
        o.step()
    for a, b in zip(model.parameters(), twin.parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)


def test_bench_commands_report_eager_and_graph(capsys):
    assert wam_main(["bench", "train", "--model", "unet", "--device", "cpu", "--steps", "1", "--warmup", "1",
                     "--batch-size", "2", "--roi", "5"]) == 0
    out = capsys.readouterr().out
    assert "eager:" in out and "samples/s" in out and "graph: n/a (CUDA graphs need a CUDA device)" in out
    assert wam_main(["bench", "infer", "--model", "unet", "--device", "cpu", "--roi", "5",
                     "--repeats", "2"]) == 0
    out = capsys.readouterr().out
    assert "eager: batch-1" in out and "batch-5" in out and "graph: n/a" in out


def test_train_cli_cuda_graphs_flag(tiny_store, tmp_path):
    import json

    assert wam_main(["train", "--data", str(tiny_store.path), "--model", "unet", "--out", str(tmp_path / "r"),
                     "--epochs", "1", "--batch-size", "8", "--device", "cpu", "--no-cuda-graphs"]) == 0
    body = json.loads((tmp_path / "r" / "config.json").read_text())
    assert body["config"]["cuda_graphs"] is False and body["config"]["channels_last"] is False


# --- CUDA ----------------------------------------------------------------------------------------

@pytest.mark.gpu
@cuda
@pytest.mark.parametrize("autocast", [False, True])
@pytest.mark.parametrize("name", ["dignet-l", "terrain-jepa"])
def test_world_model_graph_matches_eager_on_cuda(name, autocast, tiny_store):
    cfg = TrainConfig(model=name, data=str(tiny_store.path))
    norm = Normalization.from_store(tiny_store)
    model = build_run_model(cfg)
    graph = WorldModel(model, cfg, norm, device="cuda", autocast=autocast, cuda_graphs=True)
    eager = WorldModel(copy.deepcopy(model), cfg, norm, device="cuda", autocast=autocast, cuda_graphs=False)
    tol = {"rtol": 2e-2, "atol": 2e-3} if autocast else {"rtol": 1e-4, "atol": 1e-5}
    for b in (5, 1, 5):
        for seed in (0, 1):  # new inputs into the same static buffer give new outputs
            rng = np.random.default_rng(seed + 10 * b)
            idx = rng.choice(len(tiny_store), size=b, replace=False)
            inputs = {k: tiny_store.read(k, np.sort(idx))
                      for k in ("height", "normals", "sweep", "dig_depth", "valid")}
            (gd, gv), (ed, ev) = graph.predict(inputs), eager.predict(inputs)
            np.testing.assert_allclose(gd, ed, equal_nan=True, **tol)
            np.testing.assert_allclose(gv, ev, **tol)
    assert graph.graph_status == "graph", graph.graph_status
    assert sorted(graph._graphed.captured_shapes) == [(1, 6, 16, 16), (5, 6, 16, 16)]


@pytest.mark.gpu
@cuda
@pytest.mark.parametrize("name, options", [("dignet-s", {}),
                                           ("terrain-jepa", TINY_JEPA["extra"]["model_options"])])
def test_captured_training_steps_match_eager_on_cuda(name, options):
    # The eager twins run the graph's optimizer mode, so the runs differ by the capture alone. Some
    # backward kernels (bilinear upsampling) add with atomics even under cudnn.deterministic, and 8
    # training steps amplify that: on an H100 the two runs' loss terms came up to 2.7e-3 apart (the
    # eager twin then also ran plain AdamW). So the graph must stay as close to an eager run as a
    # second eager run does (a graph that replayed stale weights or skipped the update would not).
    torch.backends.cudnn.deterministic = True  # the comparison, not speed
    try:
        eager, em, _, _ = _twin_steps(name, device="cuda", options=options, steps=8, graphed=False,
                                      capturable=True)
        again, am, _, _ = _twin_steps(name, device="cuda", options=options, steps=8, graphed=False,
                                      capturable=True)
        graph, gm, runner, messages = _twin_steps(name, device="cuda", options=options, steps=8, graphed=True)
    finally:
        torch.backends.cudnn.deterministic = False
    assert runner.captured and runner.replays == 5 and runner.eager_steps == 3, messages
    print(f"{name}: eager losses {eager[:, 0].tolist()}\n{name}: again {again[:, 0].tolist()}\n"
          f"{name}: graph losses {graph[:, 0].tolist()}")
    # The first loss comes before any update: same weights, same batch.
    torch.testing.assert_close(graph[0], eager[0], rtol=1e-6, atol=1e-7)
    noise = float((again - eager).abs().max())
    off = float((graph - eager).abs().max())
    assert off <= 10 * noise + 1e-4 * float(eager.abs().max()), (off, noise)
    # Weights (and Terrain-JEPA's EMA buffers, updated by the hook inside the graph) agree as well, as
    # whole tensors against the size of the 8 steps' update. Not element by element: Adam moves a
    # weight by about lr whatever its gradient's size, so where atomics flip the sign of a near-zero
    # gradient one element ends ~2 lr off (an H100 run: 1.9e-3 in a Terrain-JEPA conv whose second
    # eager run was 3e-5 off). A graph that skipped or repeated updates would be off by the update.
    cfg = TrainConfig(model=name, extra={"model_options": options}, seed=3)
    initial = build_run_model(cfg).state_dict()
    for (k, a), b, c in zip(em.state_dict().items(), gm.state_dict().values(), am.state_dict().values(),
                            strict=True):
        if not a.is_floating_point():
            assert torch.equal(a, b), k
            continue
        update = float((a.cpu() - initial[k]).norm())
        w_noise = float((c - a).norm())
        w_off = float((b - a).norm())
        assert w_off <= 10 * w_noise + 0.05 * update + 1e-7, (k, w_off, w_noise, update)


@pytest.mark.gpu
@cuda
@pytest.mark.parametrize("setup", [TINY, TINY_JEPA], ids=["unet", "terrain-jepa"])
def test_graph_training_loss_trajectory_matches_eager_on_cuda(setup, tiny_store, tmp_path):
    histories = []
    for flag in (False, True):
        cfg = TrainConfig(data=str(tiny_store.path), device="cuda", epochs=4, batch_size=4, cuda_graphs=flag,
                          **setup)
        lines: list[str] = []
        histories.append(train(cfg, out=tmp_path / f"g{flag}", log=lines.append).history)
        assert any("CUDA graph: training step captured" in s for s in lines) == flag, lines
    for a, b in zip(*histories, strict=True):
        print(f"epoch {a['epoch']:.0f}: eager {a['train_loss']:.5f}/{a['val_loss']:.5f} "
              f"graph {b['train_loss']:.5f}/{b['val_loss']:.5f}")
        # bf16 autocast in both; only kernel choice and atomics differ.
        assert b["train_loss"] == pytest.approx(a["train_loss"], rel=3e-2)
        assert b["val_loss"] == pytest.approx(a["val_loss"], rel=3e-2)
        assert isinstance(b["lr"], float)


@pytest.mark.gpu
@cuda
def test_eager_run_resumes_with_graphs_on_cuda(tiny_store, tmp_path):
    base = {"data": str(tiny_store.path), "device": "cuda", "batch_size": 4, **TINY}
    train(TrainConfig(epochs=1, cuda_graphs=False, **base), out=tmp_path / "r", log=None)
    lines: list[str] = []
    done = train(TrainConfig(epochs=3, cuda_graphs=True, **base), out=tmp_path / "r", log=lines.append)
    assert done.status == "done" and done.epochs_completed == 3 and done.epochs_this_call == 2
    assert any("captured" in s for s in lines)
    assert done.history[-1]["train_loss"] < done.history[0]["train_loss"]


@pytest.mark.gpu
@cuda
def test_static_graph_replays_the_eager_result_for_new_inputs():
    from wam.train.cuda_graph import StaticGraph

    dev = torch.device("cuda")
    w = torch.randn(16, 16, device=dev)

    def fn(x, b):
        return torch.tanh(x @ w + b), (x * 2).sum(dim=1)

    gen = torch.Generator(device="cpu").manual_seed(0)
    x0, b0 = torch.randn(8, 16, generator=gen).to(dev), torch.randn(16, generator=gen).to(dev)
    graph = StaticGraph(fn, [x0, b0], warmup=2, context=torch.inference_mode)
    for _ in range(3):
        x, b = torch.randn(8, 16, generator=gen).to(dev), torch.randn(16, generator=gen).to(dev)
        with torch.inference_mode():
            got = [t.clone() for t in graph(x, b)]
            want = fn(x, b)
        for g, e in zip(got, want, strict=True):
            torch.testing.assert_close(g, e)
    assert graph.fits([x, b]) and not graph.fits([x[:4], b])


@pytest.mark.gpu
@cuda
def test_step_checkpoints_resume_mid_epoch_with_graphs_on_cuda(store_factory, tmp_path):
    # 54 steps an epoch at batch 1: the budget check at step 50 cuts the first epoch; the resumed run
    # re-captures its graph and ends where an uninterrupted graph run ends.
    store = store_factory("steps", episodes=10, splits=["train"] * 9 + ["val"])
    base = {"data": str(store.path), "device": "cuda", "batch_size": 1, "epochs": 2, "checkpoint_every": 7,
            "cuda_graphs": True, **{k: v for k, v in TINY.items() if k != "device"}}
    whole = train(TrainConfig(**base), out=tmp_path / "a", log=None)
    cut = train(TrainConfig(**base, time_budget_s=0.0), out=tmp_path / "b", log=None)
    assert cut.status == "time-budget" and cut.epochs_completed == 0
    lines: list[str] = []
    done = train(TrainConfig(**base), out=tmp_path / "b", log=lines.append)
    assert any("resuming in epoch 1 after step 50" in s for s in lines)
    assert any("captured" in s for s in lines)
    assert done.status == "done" and done.epochs_completed == 2
    for a, b in zip(whole.history, done.history, strict=True):
        assert b["train_loss"] == pytest.approx(a["train_loss"], rel=3e-2)
        assert b["val_loss"] == pytest.approx(a["val_loss"], rel=3e-2)
