from __future__ import annotations

import json

import numpy as np
import pytest

pytest.importorskip("wam.datagen.minslope.gym_env", reason="the MinSlope gym environment has not landed")


def test_sac_trains_resumes_and_acts(tmp_path, small_env_factory):
    from wam.plan.sac import FINAL, PROGRESS, SacActor, SacSettings, train_sac

    settings = SacSettings(
        total_steps=160, learning_starts=64, buffer_size=1000, batch_size=32, save_every=80
    )
    # A zero time budget stops at the first step: resumable, not final.
    first = train_sac(tmp_path, settings=settings, device="cpu", time_budget_s=0.0, log=lambda *_: None)
    assert not first["done"] and not (tmp_path / FINAL).exists()
    rec = train_sac(tmp_path, settings=settings, device="cpu", log=lambda *_: None)
    assert rec["done"] and rec["steps"] >= 160
    assert json.loads((tmp_path / PROGRESS).read_text())["done"]
    actor = SacActor.load(tmp_path, device="cpu")
    env, _ = small_env_factory()
    a = actor.act(env)
    assert a.shape == (7,) and np.all(np.abs(a) <= 1.0)
    np.testing.assert_array_equal(a, actor.act(env))  # deterministic
    m = actor.model
    assert m.gamma == 0.995 and m.tau == 0.005 and m.batch_size == 32
    assert m.policy.net_arch == [256, 256] or m.policy_kwargs["net_arch"] == [256, 256]
