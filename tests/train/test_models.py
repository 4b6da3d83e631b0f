"""Tests of the world-model architectures, the registry and ``wam models``."""

from __future__ import annotations

import json

import pytest
import torch

from wam.cli.main import main as wam_main
from wam.errors import InputError
from wam.train.models import MODELS, ModelConfig, build_model, count_parameters, register_model

NAMES = ("dignet-l", "dignet-s", "unet", "resunet", "terrain-jepa")
# Input ablation subsets of the paper: H, H+A, H+N, H+N+A.
CHANNEL_SUBSETS = (1, 3, 4, 6)

torch.set_num_threads(2)


@pytest.fixture(scope="module")
def models():
    """One eval-mode instance of each model at six inputs, built once for the module."""
    return {name: build_model(name, in_channels=6, seed=0).eval() for name in NAMES}


def _forward(model, batch: int, channels: int, cells: int, *, seed: int = 1):
    x = torch.randn(batch, channels, cells, cells, generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        return model(x)


def test_registry_has_the_five_models():
    assert set(NAMES) <= set(MODELS)
    for name in NAMES:
        assert MODELS[name].paper_params > 0


def test_unknown_model_and_bad_channels_raise_input_error():
    with pytest.raises(InputError, match="unknown model 'dignet-xl'"):
        build_model("dignet-xl")
    with pytest.raises(InputError, match="in_channels must be >= 1"):
        build_model("unet", in_channels=0)


def test_register_model_rejects_a_taken_name():
    with pytest.raises(ValueError, match="already registered"):
        register_model("unet")(type("Other", (torch.nn.Module,), {"paper_params": 1.0}))


def test_config_round_trips_and_rebuilds(models):
    model = build_model("dignet-s", in_channels=4, seed=3)
    data = json.loads(json.dumps(model.config.to_dict()))
    rebuilt = build_model(ModelConfig.from_dict(data), seed=3)
    assert rebuilt.config == model.config
    for (ka, a), (kb, b) in zip(model.state_dict().items(), rebuilt.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(a, b)
    with pytest.raises(InputError, match="model config"):
        ModelConfig.from_dict({"in_channels": 6})


@pytest.mark.parametrize("name", NAMES)
def test_parameter_count_within_three_percent_of_paper(models, name):
    model = models[name]
    count = count_parameters(model)
    assert abs(count.trained / model.paper_params - 1.0) < 0.03, (name, count)
    assert count.trained == sum(p.numel() for p in model.parameters() if p.requires_grad)
    assert (count.ema > 0) == (name == "terrain-jepa")


def test_jepa_ema_target_is_a_copy_of_the_context_encoder(models):
    jepa = models["terrain-jepa"]
    assert count_parameters(jepa).ema == sum(p.numel() for p in jepa.context_encoder.parameters())


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("cells", [25, 50])
def test_forward_shapes_and_nonnegative_volume(models, name, cells):
    delta_h, volume = _forward(models[name], 2, 6, cells)
    assert delta_h.shape == (2, cells, cells)
    assert volume.shape == (2,)
    assert torch.isfinite(delta_h).all() and torch.isfinite(volume).all()
    assert (volume >= 0).all()


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("channels", CHANNEL_SUBSETS)
def test_any_input_channel_count(name, channels):
    model = build_model(name, in_channels=channels, seed=0).eval()
    delta_h, volume = _forward(model, 1, channels, 25)
    assert delta_h.shape == (1, 25, 25) and volume.shape == (1,)


def test_global_60_forward_unet():
    model = build_model("unet", seed=0).eval()
    delta_h, volume = _forward(model, 1, 6, 300)
    assert delta_h.shape == (1, 300, 300) and volume.shape == (1,)


@pytest.mark.slow
@pytest.mark.parametrize("name", NAMES)
def test_global_60_forward_all(models, name):
    delta_h, volume = _forward(models[name], 1, 6, 300)
    assert delta_h.shape == (1, 300, 300) and volume.shape == (1,)
    assert torch.isfinite(delta_h).all() and (volume >= 0).all()


def test_dignet_l_feature_maps_match_the_paper(models):
    """Encoder 50^2x32, 25^2x64, 13^2x128, 7^2x256; decoder 13^2x128, 25^2x64, 50^2x32."""
    model = models["dignet-l"]
    x = torch.randn(1, 6, 50, 50)
    with torch.no_grad():
        skips, bottom = model.encoder(x)
        shapes = [tuple(t.shape[1:]) for t in [*skips, bottom]]
        assert shapes == [(32, 50, 50), (64, 25, 25), (128, 13, 13), (256, 7, 7)]
        decoded = []
        hooks = [s.register_forward_hook(lambda _m, _i, out: decoded.append(tuple(out.shape[1:])))
                 for s in model.decoder.stages]
        model(x)
        for hook in hooks:
            hook.remove()
    assert decoded == [(128, 13, 13), (64, 25, 25), (32, 50, 50)]
    assert [b.conv1[0].dilation for b in model.bottleneck.branches] == [(1, 1), (2, 2), (4, 4)]
    assert model.bottleneck.project[0].in_channels == 768 and model.bottleneck.project[0].out_channels == 256


def test_softplus_keeps_volume_nonnegative_when_the_logit_is_very_negative():
    model = build_model("dignet-s", seed=0).eval()
    with torch.no_grad():
        model.volume_head.mlp[-1].bias.fill_(-200.0)
        _, volume = _forward(model, 3, 6, 25)
    assert (volume >= 0).all() and volume.max() < 1e-6


@pytest.mark.parametrize("name", NAMES)
def test_gradients_reach_every_parameter(name):
    model = build_model(name, seed=0).train()
    x = torch.randn(2, 6, 25, 25, generator=torch.Generator().manual_seed(2))
    delta_h, volume = model(x)
    (delta_h.square().mean() + volume.mean()).backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not missing, missing
    assert all(not b.requires_grad for b in model.buffers())


def test_jepa_auxiliary_loss_decreases_and_ema_target_moves():
    model = build_model("terrain-jepa", seed=0, predictor_depth=2).train()
    gen = torch.Generator().manual_seed(4)
    x = torch.randn(4, 6, 25, 25, generator=gen)
    delta_h = torch.randn(4, 25, 25, generator=gen)
    valid = torch.ones(4, 25, 25)
    target_before = {k: v.clone() for k, v in model.target_encoder.weights().items()}
    optimizer = torch.optim.AdamW(model.parameters(), lr=1e-3)
    losses = []
    for _ in range(6):
        model(x)
        loss = model.auxiliary_loss(x, delta_h, valid)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        model.after_optimizer_step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.8 * losses[0], losses
    moved = [k for k, v in model.target_encoder.weights().items() if not torch.equal(v, target_before[k])]
    assert moved, "EMA target did not move"
    # One more update follows xi <- m xi + (1 - m) theta exactly.
    name, theta = next(iter(model.context_encoder.named_parameters()))
    xi = model.target_encoder.weights()[name].clone()
    model.after_optimizer_step()
    m = model.ema_momentum
    torch.testing.assert_close(model.target_encoder.weights()[name], m * xi + (1 - m) * theta.detach())


def test_jepa_target_sees_delta_h_on_valid_pixels_only():
    model = build_model("terrain-jepa", in_channels=3, seed=0, predictor_depth=1).eval()
    gen = torch.Generator().manual_seed(5)
    x = torch.randn(2, 3, 25, 25, generator=gen)
    delta_h = torch.randn(2, 25, 25, generator=gen)
    valid = torch.ones(2, 25, 25)
    valid[:, :5] = 0
    noisy = delta_h.clone()
    noisy[:, :5] = float("nan")  # invalid pixels hold NaN and must not leak in
    base = model.target_latent(x, delta_h, valid)
    torch.testing.assert_close(model.target_latent(x, noisy, valid), base)
    assert not torch.allclose(model.target_latent(x, delta_h + 1.0, valid), base)


def test_jepa_cached_latent_matches_recomputation():
    model = build_model("terrain-jepa", seed=0, predictor_depth=1).train()
    gen = torch.Generator().manual_seed(6)
    x = torch.randn(2, 6, 25, 25, generator=gen)
    delta_h = torch.randn(2, 25, 25, generator=gen)
    valid = torch.ones(2, 25, 25)
    model(x)
    cached = model.auxiliary_loss(x, delta_h, valid)
    fresh = model.auxiliary_loss(x, delta_h, valid)  # cache consumed: recomputes the context path
    torch.testing.assert_close(cached, fresh)


@pytest.mark.parametrize("name", ["dignet-l", "terrain-jepa"])
def test_seeded_build_is_deterministic_and_leaves_global_rng(name):
    state = torch.get_rng_state()
    a = build_model(name, seed=7, in_channels=4).eval()
    b = build_model(name, seed=7, in_channels=4).eval()
    assert torch.equal(torch.get_rng_state(), state)
    for (ka, ta), (kb, tb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
        assert ka == kb and torch.equal(ta, tb), ka
    da, va = _forward(a, 2, 4, 25)
    db, vb = _forward(b, 2, 4, 25)
    assert torch.equal(da, db) and torch.equal(va, vb)
    c = build_model(name, seed=8, in_channels=4)
    assert not torch.equal(next(iter(c.parameters())), next(iter(a.parameters())))


def test_state_dict_reload_gives_identical_predictions():
    a = build_model("terrain-jepa", seed=1, predictor_depth=1).eval()
    b = build_model("terrain-jepa", seed=2, predictor_depth=1).eval()
    b.load_state_dict(a.state_dict())
    da, va = _forward(a, 2, 6, 25)
    db, vb = _forward(b, 2, 6, 25)
    assert torch.equal(da, db) and torch.equal(va, vb)


def test_channels_last_gives_the_same_prediction(models):
    model = build_model("dignet-s", seed=0).eval()
    x = torch.randn(2, 6, 25, 25)
    with torch.no_grad():
        ref_dh, ref_v = model(x)
        model.to(memory_format=torch.channels_last)
        dh, v = model(x.to(memory_format=torch.channels_last))
    torch.testing.assert_close(dh, ref_dh, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(v, ref_v, rtol=1e-4, atol=1e-5)


def test_cli_models_lists_all_five_within_three_percent(capsys):
    assert wam_main(["models", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    rows = {r["name"]: r for r in report["models"]}
    assert set(NAMES) <= set(rows)
    for name in NAMES:
        assert abs(rows[name]["relative_difference"]) < 0.03
    assert rows["terrain-jepa"]["ema_target"] > 0 and rows["unet"]["ema_target"] == 0
    assert wam_main(["models"]) == 0
    text = capsys.readouterr().out
    assert "dignet-l" in text and "counted:" in text


def test_cli_models_rejects_bad_channels(capsys):
    assert wam_main(["models", "--in-channels", "0"]) == 1
    assert "--in-channels must be >= 1" in capsys.readouterr().err
