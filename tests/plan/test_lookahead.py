"""wam-lookahead on a tiny setup: a validation pile, a small world model saved as a run folder."""

from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.geometry.grid import HeightGrid
from wam.geometry.roi import RoiFrame, resample_to_roi, resample_to_world, roi_spec
from wam.plan.admissibility import DecisionState, check_plans, config_for_env
from wam.plan.lookahead import LookaheadConfig, LookaheadPolicy, PredictedEnv, compounding_error
from wam.plan.policies import GeometricWMPolicy, WorldModelRanker, make_policy


@pytest.fixture(scope="module")
def saved_world_model(world_model_run):
    from wam.train.checkpoint import WorldModel

    return WorldModel.load(world_model_run, device="cpu")


@pytest.fixture(scope="module")
def world_model_run(tmp_path_factory):
    """A small randomly initialised U-Net written with the real checkpoint API (a run folder)."""
    from wam.datasets.torch_dataset import Normalization
    from wam.train.checkpoint import (
        CONFIG,
        NORM,
        WEIGHTS,
        build_run_model,
        save_json,
        save_weights,
    )
    from wam.train.config import TrainConfig

    run = tmp_path_factory.mktemp("wm-run")
    config = TrainConfig(model="unet", roi_cells=50, seed=3,
                         extra={"model_options": {"widths": [8, 16, 32, 64, 128]}})
    save_weights(build_run_model(config), run / WEIGHTS)
    config.save(run / CONFIG)
    save_json(Normalization((0.0,) * 6, (1.0,) * 6, 0.1, 6.0, 0.02).to_dict(), run / NORM)
    return run


@pytest.mark.parametrize("bad", [
    {"depth": 0}, {"depth": 2.5}, {"depth": 5}, {"width": 0}, {"discount": 0.0}, {"discount": 1.5},
    {"access_weight": float("nan")}, {"reach_m": 0.0}, {"expand_with": "random"},
])
def test_config_rejects_bad_values(bad):
    with pytest.raises(InputError, match="look-ahead"):
        LookaheadConfig(**bad)


def test_resample_to_world_inverts_resample_to_roi():
    spec = roi_spec(50)
    frame = RoiFrame(30.3, 20.1, 0.7)
    x = (np.arange(300) + 0.5) * 0.2
    world = HeightGrid(np.sin(x[:, None] / 4.0) + x[None, :] / 10.0, 0.0, 0.0, 0.2)
    roi, valid = resample_to_roi(world, frame, spec)
    assert valid.all()
    back = resample_to_world(roi, frame, spec, world)
    inside = np.isfinite(back)
    # The ROI covers 10 m x 10 m: about its area in world cells, and nothing far from it.
    assert 2300 <= inside.sum() <= 2700
    assert np.abs(back[inside] - world.z[inside]).max() < 0.03
    with pytest.raises(InputError, match="shape"):
        resample_to_world(roi[:10], frame, spec, world)
    i, j = np.nonzero(inside)
    local = frame.to_local(np.stack([(i + 0.5) * 0.2, (j + 0.5) * 0.2], axis=-1))
    assert local[:, 0].min() > -1.2 and local[:, 0].max() < 9.2 and np.abs(local[:, 1]).max() < 5.2


def test_predicted_env_plans_like_the_environment(small_env_factory):
    env, _ = small_env_factory()
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (6, 7))
    for real, pred in zip(env.plan_batch(actions), PredictedEnv.of(env).plan_batch(actions), strict=True):
        np.testing.assert_array_equal(real.e_xy, pred.e_xy)
        np.testing.assert_array_equal(real.c_xy, pred.c_xy)
        assert real.swept_volume_m3 == pred.swept_volume_m3
        assert real.corridor_height_m == pred.corridor_height_m
        np.testing.assert_array_equal(real.trajectory.lip_xyz, pred.trajectory.lip_xyz)


def test_predicted_terrain_takes_the_change_and_the_load(small_env_factory):
    env, _ = small_env_factory()
    root = PredictedEnv.of(env)
    plan = env.plan_batch(np.zeros((1, 7)))[0]
    delta = np.full(env.terrain.z.shape, np.nan)
    delta[100:110, 100:110] = -0.5
    nxt = root.after(plan, delta, 4.0)
    assert nxt.scoop_index == root.scoop_index + 1 and nxt.prev_entry_xy == tuple(plan.e_xy)
    assert nxt.remaining_ratio == pytest.approx(1.0 - 4.0 / env.initial_volume_m3)
    changed = nxt.terrain.z != env.terrain.z
    assert changed.sum() <= 100 and changed[100:110, 100:110].any()
    assert (nxt.terrain.z >= 0).all()
    np.testing.assert_array_equal(root.terrain.z, env.terrain.z)  # the copy, not the root, changed


def test_depth_one_is_the_greedy_wam_choice(small_env_factory, untrained_proposal, saved_world_model):
    env, seed = small_env_factory(small=True)
    greedy = make_policy("wam", proposal=untrained_proposal, world_model=saved_world_model)
    look = make_policy("wam-lookahead", proposal=untrained_proposal, world_model=saved_world_model,
                       lookahead=LookaheadConfig(depth=1))
    g, d = greedy.decide(env, episode_seed=seed), look.decide(env, episode_seed=seed)
    assert d.index == g.index
    np.testing.assert_array_equal(d.action, g.action)
    np.testing.assert_allclose(d.predicted_volume_m3, g.predicted_volume_m3, rtol=1e-5)


class _Unbatched(LookaheadPolicy):
    """The same search, each candidate predicted in its own world-model call."""

    def _predict_level(self, nodes, timing):
        for n in nodes:
            vols, dhs, frames = [], [], []
            for k in range(len(n.cs)):
                one = type(n.cs)(n.cs.actions[k:k + 1], n.cs.plans[k:k + 1], n.cs.source)
                single = type(nodes[0])(n.env, one)
                super()._predict_level([single], timing)
                vols.append(single.volume[0])
                dhs.append(single.delta_h[0])
                frames.extend(single.frames)
            n.volume, n.delta_h, n.frames = np.array(vols), np.stack(dhs), frames


def test_lookahead_executes_only_the_first_admissible_scoop(small_env_factory, saved_world_model):
    env, seed = small_env_factory(small=True)
    ranker = WorldModelRanker(saved_world_model)
    config = LookaheadConfig(depth=2, width=2)
    before = env.terrain.z.copy()
    pol = LookaheadPolicy(None, ranker, config=config)
    d = pol.decide(env, episode_seed=seed)
    # Deciding digs nothing: the terrain and the decision state are those before.
    np.testing.assert_array_equal(env.terrain.z, before)
    assert env.scoop_index == 0
    report = check_plans(d.candidates.actions, d.candidates.plans, DecisionState.from_env(env),
                         config=config_for_env(env, pol.admissibility))
    assert report.admissible[d.index]
    np.testing.assert_array_equal(d.action, d.candidates.actions[d.index])
    assert d.timing["inference"] > 0 and d.timing["rasterisation"] > 0
    # Batching a depth level changes no choice.
    u = _Unbatched(None, ranker, config=config).decide(env, episode_seed=seed)
    assert u.index == d.index
    np.testing.assert_allclose(u.predicted_volume_m3, d.predicted_volume_m3, rtol=1e-4, atol=1e-5)
    # The world-model ranking of the same Geometric-5 set picks among the same candidates.
    g = GeometricWMPolicy(ranker).decide(env, episode_seed=seed)
    np.testing.assert_array_equal(g.candidates.actions, d.candidates.actions)
    # Receding horizon: one executed scoop per decision.
    env.step(d.action)
    assert env.scoop_index == 1


def test_compounding_error_rows(small_env_factory, saved_world_model):
    env, seed = small_env_factory(small=True)
    rows = compounding_error(env, saved_world_model, episode_seed=seed, horizon=2, starts=1)
    assert [r["scoops"] for r in rows] == [1, 2]
    for r in rows:
        assert np.isfinite(r["mae_m"]) and r["mae_m"] >= 0 and 0.0 <= r["iou"] <= 1.0
        assert r["simulated_load_m3"] >= 0
    assert env.scoop_index == 2


def test_registered_policy_runs_a_short_closed_loop(small_env_factory, untrained_proposal, saved_world_model):
    from wam.plan.closed_loop import run_episode

    env, seed = small_env_factory(small=True, max_scoops=2)
    pol = make_policy("wam-lookahead", proposal=untrained_proposal, world_model=saved_world_model,
                      lookahead=LookaheadConfig.parse("depth=2,width=2,expand_with=diffusion"))
    assert pol.config.expand_with == "diffusion" and pol.config.depth == 2
    res = run_episode(env, pol, episode_seed=seed)
    assert res.policy == "wam-lookahead" and res.n_scoops == 2 and env.scoop_index == 2
    assert res.timing_ms["inference"]["mean"] > 0


def test_options_parse_and_fail_in_one_line():
    assert LookaheadConfig.parse("depth=3, width=1,discount=0.95") == LookaheadConfig(depth=3, width=1,
                                                                                     discount=0.95)
    assert LookaheadConfig.parse(None) == LookaheadConfig()
    for bad in ("depth", "depht=2", "width=two", "depth=9"):
        with pytest.raises(InputError, match="look-ahead"):
            LookaheadConfig.parse(bad)


def test_validation_split_plays_validation_piles_only():
    from wam.datagen.minslope import test_configurations, validation_configurations
    from wam.plan.evaluate import EvalSettings, episode_env, evaluate

    _, seed = episode_env(0, EvalSettings(split="validation", episodes=2))
    assert seed == validation_configurations(2)[0][2]
    assert seed not in {c[2] for c in test_configurations(32)}
    with pytest.raises(InputError, match="split"):
        evaluate(["geometric-heuristic"], out_dir="unused", settings=EvalSettings(split="train"))


def test_tune_and_compounding_commands(tmp_path, world_model_run, untrained_proposal):
    import json

    from wam.cli.main import main

    proposal = untrained_proposal.save(tmp_path / "proposal")
    out = tmp_path / "tune"
    argv = ["plan", "tune-lookahead", "--proposal", str(proposal), "--world-model", str(world_model_run),
            "--out", str(out), "--episodes", "1", "--max-scoops", "1", "--depths", "1,2", "--widths", "2",
            "--workers", "1", "--device", "cpu"]
    assert main(argv) == 0  # every journal complete (at the one-scoop limit)
    rows = json.loads((out / "tuning.json").read_text())["rows"]
    assert {r["options"] for r in rows} == {"wam", "d1-w2-g0.9-a0.1", "d2-w2-g0.9-a0.1"}
    # Depth 1 is the greedy choice: the same first scoop, the same load.
    load = {r["options"]: r["mean_load_m3"] for r in rows}
    assert load["d1-w2-g0.9-a0.1"] == pytest.approx(load["wam"])
    assert "--lookahead depth=" in (out / "tuning.md").read_text()
    assert main(argv) == 0 and json.loads((out / "tuning.json").read_text())["rows"] == rows  # resumes
    report = tmp_path / "compounding.json"
    assert main(["plan", "compounding", "--world-model", str(world_model_run), "--episodes", "1",
                 "--starts", "1", "--horizon", "2", "--device", "cpu", "--out", str(report)]) == 0
    table = json.loads(report.read_text())["table"]
    assert [t["scoops"] for t in table] == [1, 2] and all(t["windows"] == 1 for t in table)
    assert main(["plan", "compounding", "--world-model", str(world_model_run), "--horizon", "0"]) == 1
