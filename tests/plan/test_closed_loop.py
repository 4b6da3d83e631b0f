from __future__ import annotations

import numpy as np
import pytest

from wam.errors import InputError
from wam.plan.closed_loop import run_episode
from wam.plan.policies import POLICY_NAMES, STAGES, make_policy


def test_geometric_heuristic_depletes_a_small_pile_to_its_threshold(small_env_factory):
    env, seed = small_env_factory(small=True, residual_threshold=0.85, max_scoops=60)
    v0 = env.initial_volume_m3
    res = run_episode(env, make_policy("geometric-heuristic"), episode_seed=seed)
    assert res.success and env.done
    assert res.n10 == res.n_scoops < 60
    assert res.terminal_residual <= 0.85
    # Mass bookkeeping: what left the workspace is what the bucket loaded.
    removed = v0 - env.remaining_volume_m3
    assert removed == pytest.approx(sum(res.volumes_m3), rel=1e-6, abs=1e-6)
    assert 0.0 < res.mean_load_m3 <= 1.25 * env.capacity_m3
    assert len(res.remaining) == res.n_scoops and np.all(np.diff(res.remaining) <= 1e-12)
    assert set(res.timing_ms) >= {"proposal", "admissibility", "total"}


@pytest.mark.parametrize("name", ["diffusion-direct", "wam", "geometric-wm"])
def test_short_closed_loop_terminates_at_scoop_limit(
    name, small_env_factory, untrained_proposal, tiny_world_model
):
    env, seed = small_env_factory(small=True, max_scoops=4)
    pol = make_policy(name, proposal=untrained_proposal, world_model=tiny_world_model)
    res = run_episode(env, pol, episode_seed=seed)
    assert res.n_scoops == 4 and env.done and not res.success and res.n10 is None
    assert sum(res.sources.values()) == 4
    for stage in STAGES:
        assert stage in res.timing_ms
    if name != "diffusion-direct":
        assert res.timing_ms["inference"]["mean"] > 0.0 and res.timing_ms["rasterisation"]["mean"] > 0.0


def test_wam_picks_the_largest_predicted_volume(small_env_factory, untrained_proposal, tiny_world_model):
    env, seed = small_env_factory(small=True)
    d = make_policy("wam", proposal=untrained_proposal, world_model=tiny_world_model).decide(
        env, episode_seed=seed
    )
    assert d.predicted_volume_m3.shape == (len(d.candidates),)
    assert d.index == int(np.argmax(d.predicted_volume_m3))
    np.testing.assert_array_equal(d.action, d.candidates.actions[d.index])
    direct = make_policy("diffusion-direct", proposal=untrained_proposal).decide(env, episode_seed=seed)
    # Same seed schedule, same filter -> the same candidate set; direct executes D_0.
    np.testing.assert_array_equal(direct.candidates.actions, d.candidates.actions)
    assert direct.index == 0


def test_registry_names_and_missing_models():
    assert set(POLICY_NAMES) == {
        "diffusion-direct", "wam", "geometric-heuristic", "geometric-wm", "sac", "wam-lookahead"
    }
    with pytest.raises(InputError, match="--proposal"):
        make_policy("wam")
    with pytest.raises(InputError, match="unknown policy"):
        make_policy("greedy")


def test_minslope_env_is_a_planning_env(small_env_factory):
    from wam.plan.protocol import PlannedScoop, PlanningEnv, ScoopOutcome

    env, _ = small_env_factory(small=True, max_scoops=2)
    assert isinstance(env, PlanningEnv)
    plans = env.plan_batch(np.zeros((2, 7)))
    assert all(isinstance(p, PlannedScoop) for p in plans)
    assert isinstance(env.step(plans[0].action), ScoopOutcome)
    assert not isinstance(object(), PlanningEnv)
