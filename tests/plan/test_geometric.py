from __future__ import annotations

import numpy as np
import pytest

from wam.plan.admissibility import AdmissibilityConfig, DecisionState, PlanQuantities, check_plans
from wam.plan.geometric import (
    ROLE_NAMES,
    assign_roles,
    build_geometric5,
    j_geom,
    j_role,
    role_targets,
)


def test_role_targets_offsets_and_clipping():
    anchor = np.array([0.0, 0.0, 0.1, 0.2, 0.3, 0.0, 0.5])
    t = role_targets(anchor)
    np.testing.assert_allclose(t[0], anchor)
    np.testing.assert_allclose(t[1] - anchor, [0, 0, 0, -0.16, -0.16, 0, 0])
    np.testing.assert_allclose(t[2] - anchor, [0, 0, 0, 0.16, 0.16, 0, 0])
    np.testing.assert_allclose(t[3] - anchor, [0.035, 0.08, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(t[4] - anchor, [-0.035, -0.08, 0, 0, 0, 0, 0])
    edge = role_targets(np.array([1.0, -1.0, 0, 0.95, 0.95, 0, 0]))
    assert edge.max() <= 1.0 and edge.min() >= -1.0
    assert edge[2, 3] == 1.0 and edge[3, 0] == 1.0 and edge[4, 1] == -1.0


def test_j_geom_terms():
    q = PlanQuantities(
        e_xy=np.array([[10.0, 10.0], [10.0, 18.0], [10.0, 10.0]]),
        b_xy=np.zeros((3, 2)),
        c_xy=np.zeros((3, 2)),
        corridor_height_m=np.array([0.0, 0.10, 0.0]),
        swept_volume_m3=np.array([5.1, 8.0, np.nan]),
    )
    state = DecisionState(3, (10.0, 10.0), 0)
    j = j_geom(q, state, target_volume_m3=5.1, capacity_m3=6.0)
    # 0: on target, no corridor, no move. 1: |6 - 5.1| + 18 * 0.05 + 0.05 * 8 + 1.5 * 0.5.
    assert j[0] == pytest.approx(0.0)
    assert j[1] == pytest.approx(0.9 + 0.9 + 0.4 + 0.75)
    assert j[2] == np.inf
    first = j_geom(q, DecisionState(0, None, 0), target_volume_m3=5.1, capacity_m3=6.0)
    assert first[1] == pytest.approx(0.9 + 0.9)  # d_e = 0 on the first scoop


def test_assign_roles_takes_nearest_unused_distinct():
    targets = role_targets(np.zeros(7))
    pool = np.vstack([targets, targets[0] + 0.001])  # a near-duplicate of the anchor
    ok = np.ones(len(pool), dtype=bool)
    chosen = assign_roles(pool, ok, np.zeros(len(pool)), targets)
    assert chosen == [0, 1, 2, 3, 4]
    ok[0] = False  # the anchor target itself inadmissible -> its near-duplicate takes the role
    assert assign_roles(pool, ok, np.zeros(len(pool)), targets)[0] == 5
    # J_role prefers the lower J_geom between equally distant candidates.
    j = j_role(
        np.array([[0.01, 0, 0, 0, 0, 0, 0], [-0.01, 0, 0, 0, 0, 0, 0]]), np.zeros(7), np.array([3.0, 1.0])
    )
    assert j[1] < j[0]


def test_geometric5_yields_five_distinct_admissible_roles(small_env_factory):
    env, seed = small_env_factory()
    cfg = AdmissibilityConfig(capacity_m3=env.capacity_m3)
    g = build_geometric5(env, episode_seed=seed, config=cfg)
    assert len(g) == 5
    assert g.roles == list(ROLE_NAMES)
    rep = check_plans(g.actions, env.plan_batch(g.actions), DecisionState.from_env(env), config=cfg)
    assert rep.admissible.all()
    d = np.linalg.norm(g.actions[:, None] - g.actions[None], axis=-1) + np.eye(5)
    assert d.min() >= 0.02
    # The anchor seeks V* = 0.85 C: its capacity-limited swept volume is within a third of V*.
    v_star = 0.85 * env.capacity_m3
    assert abs(g.plans[0].capacity_limited_volume_m3 - v_star) < v_star / 3
    # Cut variants are shorter/shallower and longer/deeper than the anchor in (l, d_max).
    assert (
        g.actions[1, 3] + g.actions[1, 4]
        < g.actions[0, 3] + g.actions[0, 4]
        < g.actions[2, 3] + g.actions[2, 4]
    )


def test_geometric5_is_deterministic(small_env_factory):
    env, seed = small_env_factory()
    a = build_geometric5(env, episode_seed=seed).actions
    b = build_geometric5(env, episode_seed=seed).actions
    np.testing.assert_array_equal(a, b)
