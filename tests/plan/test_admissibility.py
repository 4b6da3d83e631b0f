from __future__ import annotations

import numpy as np
import pytest

from wam.plan.admissibility import (
    RULES,
    AdmissibilityConfig,
    DecisionState,
    PlanQuantities,
    check,
    check_plans,
    is_distinct,
    select_distinct,
)


def _legal(n=1):
    """Quantities of a legal scoop: points well inside Omega, low corridor, 3 m^3 swept."""
    e = np.tile([[40.0, 30.0]], (n, 1))
    b = e + np.array([-4.0, 0.0])
    c = b + np.array([-3.5, 0.0])
    return np.zeros((n, 7)), PlanQuantities(e, b, c, np.full(n, 0.05), np.full(n, 3.0))


def _replace(q: PlanQuantities, **kw) -> PlanQuantities:
    d = {k: getattr(q, k).copy() for k in ("e_xy", "b_xy", "c_xy", "corridor_height_m", "swept_volume_m3")}
    d.update(kw)
    return PlanQuantities(**d)


LATER = DecisionState(scoop_index=5, prev_entry_xy=(40.0, 25.0), low_volume_streak=0)


def test_legal_action_is_accepted():
    a, q = _legal()
    rep = check(a, q, LATER)
    assert rep.admissible.tolist() == [True]
    assert all(rep.rules[r][0] for r in RULES)
    assert rep.first_violation(0) is None
    assert rep.entry_displacement_m[0] == pytest.approx(5.0)


@pytest.mark.parametrize(
    ("rule", "mutate"),
    [
        ("finite_in_range", lambda a, q: (np.array([[np.nan, 0, 0, 0, 0, 0, 0]]), q)),
        ("finite_in_range", lambda a, q: (np.array([[0, 0, 0, 1.0001, 0, 0, 0]]), q)),
        ("in_workspace", lambda a, q: (a, _replace(q, c_xy=np.array([[-0.1, 30.0]])))),
        ("in_workspace", lambda a, q: (a, _replace(q, b_xy=np.array([[60.2, 30.0]])))),
        ("corridor", lambda a, q: (a, _replace(q, corridor_height_m=np.array([0.2501])))),
        ("swept_volume", lambda a, q: (a, _replace(q, swept_volume_m3=np.array([0.049])))),
        ("swept_volume", lambda a, q: (a, _replace(q, swept_volume_m3=np.array([np.nan])))),
        (
            "entry_displacement",
            lambda a, q: (
                a,
                _replace(
                    q,
                    e_xy=np.array([[40.0, 34.5]]),
                    b_xy=np.array([[36.0, 34.5]]),
                    c_xy=np.array([[32.5, 34.5]]),
                ),
            ),
        ),
    ],
)
def test_each_rule_rejects_its_violation(rule, mutate):
    a, q = mutate(*_legal())
    rep = check(a, q, LATER)
    assert not rep.admissible[0]
    assert rep.first_violation(0) == rule
    # Only the violated rule fails (the others still pass), so each rule is tested alone.
    assert [r for r in RULES if not rep.rules[r][0]] == [rule]


def test_displacement_rule_lifted_on_first_scoop_and_after_two_low_scoops():
    a, q = _legal()
    far = _replace(
        q, e_xy=np.array([[40.0, 40.0]]), b_xy=np.array([[36.0, 40.0]]), c_xy=np.array([[32.5, 40.0]])
    )
    assert not check(a, far, LATER).admissible[0]  # 15 m from the previous entry
    assert check(a, far, DecisionState(0, None, 0)).admissible[0]
    assert not check(a, far, DecisionState(5, (40.0, 25.0), 1)).admissible[0]
    assert check(a, far, DecisionState(5, (40.0, 25.0), 2)).admissible[0]


def test_capacity_limit_and_boundaries():
    a, q = _legal()
    # Exactly at the thresholds is legal: h_cor <= 0.25, min(G, C) >= 0.05, d_e <= 9.
    edge = _replace(
        q,
        corridor_height_m=np.array([0.25]),
        swept_volume_m3=np.array([0.05]),
        e_xy=np.array([[40.0, 34.0]]),
        b_xy=np.array([[36.0, 34.0]]),
        c_xy=np.array([[32.0, 34.0]]),
    )
    assert check(a, edge, LATER).admissible[0]
    assert check(a, _replace(q, swept_volume_m3=np.array([50.0])), LATER).admissible[0]
    cfg = AdmissibilityConfig(capacity_m3=0.04)  # min(G, C) = 0.04 < 0.05
    assert not check(a, q, LATER, config=cfg).admissible[0]


def test_distinctness_in_generation_order():
    acts = np.zeros((6, 7))
    acts[1, 0] = 0.019  # too close to 0
    acts[2, 0] = 0.5
    acts[3, 0] = 0.51  # too close to 2
    acts[4, 0] = -0.5
    acts[5, 0] = 0.9
    ok = np.array([True, True, True, True, False, True])
    assert select_distinct(acts, ok, limit=5) == [0, 2, 5]
    assert select_distinct(acts, ok, limit=2) == [0, 2]
    assert select_distinct(acts, ok, accepted=acts[[5]], limit=5) == [0, 2]
    assert is_distinct(acts[1], acts[[0]], delta=0.019)
    assert not is_distinct(acts[1], acts[[0]], delta=0.02)


def test_agrees_with_the_environment_planner(small_env_factory, rng):
    """On real plans, the policies' filter and the environment's mask (the same rules of
    wam.geometry.admissibility) agree: same state, same capacity, same verdicts."""
    from wam.datagen.minslope import admissible_mask

    env, _ = small_env_factory()
    a = rng.uniform(-1.0, 1.0, size=(64, 7))
    plans = env.plan_batch(a)
    ours = check_plans(
        a, plans, DecisionState.from_env(env), config=AdmissibilityConfig(capacity_m3=env.capacity_m3)
    )
    assert ours.admissible.tolist() == admissible_mask(plans, env).tolist()
    assert 0 < ours.admissible.sum() < len(a) or ours.admissible.all()
