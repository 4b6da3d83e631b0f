"""`wam/MinSlope-v0`: registration, the 231-D observation, the paper's reward, termination."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from wam.datagen.minslope import MATERIALS, MinSlopeEnv, geometries
from wam.datagen.minslope.gym_env import ENV_ID, OBS_DIM, observation_of, sac_reward


def test_registered_env_passes_the_gymnasium_checker():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, max_scoops=5)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=4)
    assert obs.shape == (OBS_DIM,) == (231,) and obs.dtype == np.float32
    assert np.all(np.abs(obs) <= 1.0)
    again, info2 = env.reset(seed=4)
    assert np.array_equal(obs, again) and info == info2


def test_observation_encodes_the_context():
    sim = MinSlopeEnv(geometries("train")[0], MATERIALS["moist_sand"], seed=0)
    obs = observation_of(sim)
    assert obs[-1] == pytest.approx(1.0)  # remaining ratio 1 -> +1
    assert obs[-2] == pytest.approx(2 * 3000 / 5000 - 1)  # cohesion 3 kPa of [0, 5] kPa
    peak = float(sim.heights.max())
    assert peak < 15.0 and obs[-4] == pytest.approx(2 * peak / 15.0 - 1, abs=1e-6)


def test_reward_follows_the_paper():
    diag = {"max_pitch_deg": 14.0, "max_roll_deg": 5.0, "max_slip": 0.2, "drive_energy_J": 5e5}
    v, c = 4.0, 6.0
    r_dyn = v - 0.1 * 0.2 - 2e-8 * 5e5 - 8e-4 * (2.0**2)
    assert sac_reward(v, diag, 0.5, c) == pytest.approx(v / c - 0.08 + 0.1 * r_dyn / c)
    assert sac_reward(v, diag, 0.05, c) - sac_reward(v, diag, 0.5, c) == pytest.approx(2.0)
    low = sac_reward(0.1, diag, 0.5, c)
    assert low == pytest.approx(0.1 / c - 0.08 - 0.15 + 0.1 * (0.1 - 0.02 - 0.01 - 0.0032) / c)


def test_episode_truncates_at_the_scoop_limit():
    env = gym.make(ENV_ID, max_scoops=3)
    env.reset(seed=1)
    flags = [env.step(env.action_space.sample())[2:4] for _ in range(3)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])


def test_make_without_importing_wam_first_and_the_entry_point(tmp_path):
    import subprocess
    import sys
    import tomllib
    from importlib.metadata import EntryPoint
    from pathlib import Path

    code = ("import gymnasium, sys; env = gymnasium.make('wam.datagen.minslope.gym_env:wam/MinSlope-v0', "
            "max_scoops=2); print(env.spec.max_episode_steps, env.reset(seed=0)[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                         check=True)
    assert out.stdout.split() == ["1600", "(231,)"]
    assert gym.spec(ENV_ID).max_episode_steps == 1600
    pyproject = tomllib.loads((Path(__file__).parents[2] / "pyproject.toml").read_text())
    entries = pyproject["project"]["entry-points"]["gymnasium.envs"]
    for name, value in entries.items():
        EntryPoint(name, value, "gymnasium.envs").load()()  # resolves and registers (idempotent)
    assert ENV_ID in gym.registry


def test_rgb_array_render_shows_the_last_scoop_and_both_checkers_pass():
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, max_scoops=4, render_mode="rgb_array")
    check_env(env.unwrapped)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(env.unwrapped, warn=True)
    env.reset(seed=2)
    before = env.render()
    assert before.shape == (300, 300, 3) and before.dtype == np.uint8
    red = before[..., 0].astype(int) - before[..., 1]
    for _ in range(4):
        *_, info = env.step(np.array([0, 0, 0, 0.5, 0.5, 0, 0], np.float32))
        if info["volume_m3"] > 0.5:
            break
    after = env.render()
    assert info["volume_m3"] > 0.5
    changed = (after[..., 0].astype(int) - after[..., 1] > 100) & ~(red > 100)
    assert changed.sum() > 20  # the scoop's cells are tinted red
    assert (after == 255).all(axis=-1).sum() > 10  # the approach line is drawn in white
