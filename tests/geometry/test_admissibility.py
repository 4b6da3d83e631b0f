"""The geometric admissibility rules: one test per rule (its violation rejected, a legal action
accepted, the boundary values), the per-rule report, and distinctness."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from wam.geometry.admissibility import (
    DEFAULT_CONFIG,
    RULES,
    AdmissibilityConfig,
    DecisionState,
    PlanQuantities,
    check,
    corridor_clear,
    enough_swept_volume,
    entry_displacement_m,
    entry_within_reach,
    finite_in_range,
    inside_workspace,
    is_distinct,
    relocation_allowed,
    select_distinct,
)

PREV = (40.0, 25.0)
LATER = DecisionState(scoop_index=5, prev_entry_xy=PREV, low_volume_streak=0)


def legal(n: int = 1) -> tuple[np.ndarray, PlanQuantities]:
    """A legal scoop: e 5 m from the previous entry, points well inside Omega, low corridor, 3 m^3."""
    e = np.tile([[40.0, 30.0]], (n, 1))
    b = e + np.array([-4.0, 0.0])
    c = b + np.array([-3.5, 0.0])
    return np.zeros((n, 7)), PlanQuantities(e, b, c, np.full(n, 0.05), np.full(n, 3.0))


def with_(q: PlanQuantities, **kw) -> PlanQuantities:
    return dataclasses.replace(q, **kw)


def failing(actions, q, state=LATER, **kw) -> list[str]:
    rep = check(actions, q, state, **kw)
    assert rep.admissible[0] == (rep.violations(0) == [])
    return rep.violations(0)


def test_paper_thresholds_are_the_defaults_and_frozen():
    cfg = AdmissibilityConfig()
    assert (cfg.workspace_min_m, cfg.workspace_max_m) == (0.0, 60.0)
    assert cfg.max_corridor_height_m == 0.25
    assert cfg.min_swept_volume_m3 == 0.05
    assert cfg.max_entry_displacement_m == 9.0
    assert (cfg.low_volume_m3, cfg.relocation_streak) == (0.25, 2)
    assert cfg.distinct_delta == 0.02
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.max_corridor_height_m = 1.0  # type: ignore[misc]
    assert cfg.with_capacity(None) is cfg and cfg.with_capacity(6.0) is cfg
    assert cfg.with_capacity(4.5).capacity_m3 == 4.5 and cfg.with_capacity(4.5).max_corridor_height_m == 0.25


def test_legal_action_passes_every_rule():
    a, q = legal(3)
    rep = check(a, q, LATER)
    assert rep.admissible.tolist() == [True, True, True]
    assert all(rep.rules[r].all() for r in RULES)
    assert rep.rejections() == dict.fromkeys(RULES, 0)
    assert rep.entry_displacement_m == pytest.approx([5.0, 5.0, 5.0])


def test_rule_finite_in_range():
    a = np.array(
        [
            [0, 0, 0, 0, 0, 0, 0],
            [1, -1, 1, -1, 1, -1, 1],  # the box's corners are legal
            [0, 0, 0, 1.0 + 1e-9, 0, 0, 0],
            [0, 0, 0, 0, 0, -1.0 - 1e-9, 0],
            [np.nan, 0, 0, 0, 0, 0, 0],
            [0, 0, np.inf, 0, 0, 0, 0],
            [0, 0, 0, 0, 0, 0, -np.inf],
        ]
    )
    assert finite_in_range(a).tolist() == [True, True, False, False, False, False, False]
    _, q = legal(len(a))
    rep = check(a, q, LATER)
    assert [rep.violations(i) for i in range(len(a))] == [[], []] + [["finite_in_range"]] * 5


@pytest.mark.parametrize("point", ["e_xy", "b_xy", "c_xy"])
def test_rule_in_workspace(point):
    a, q = legal()
    base = getattr(q, point)
    # Omega is closed: its edges are inside, anything beyond (or NaN) is out.
    for xy, ok in [
        ((0.0, 30.0), True),
        ((60.0, 60.0), True),
        ((-1e-9, 30.0), False),
        ((30.0, 60.0 + 1e-9), False),
        ((np.nan, 30.0), False),
    ]:
        moved = base.copy()
        moved[0] = xy
        q2 = with_(q, **{point: moved})
        # Keep the entry displacement out of it when e moves (first scoop lifts that rule).
        state = DecisionState() if point == "e_xy" else LATER
        assert failing(a, q2, state) == ([] if ok else ["in_workspace"]), (point, xy)
    pts = np.array([[[0.0, 0.0], [60.0, 60.0]], [[0.0, 0.0], [60.1, 0.0]]])
    assert inside_workspace(pts).tolist() == [True, False]
    assert inside_workspace(pts, config=AdmissibilityConfig(workspace_max_m=61.0)).tolist() == [True, True]


def test_rule_corridor():
    h = np.array([-0.3, 0.0, 0.25, 0.25 + 1e-9, 1.0, np.nan])
    with np.errstate(invalid="ignore"):
        assert corridor_clear(h).tolist() == [True, True, True, False, False, False]
    a, q = legal(len(h))
    rep = check(a, with_(q, corridor_height_m=h), LATER)
    assert (~rep.rules["corridor"]).sum() == 3 and rep.rejections()["corridor"] == 3
    assert rep.violations(3) == ["corridor"]
    assert corridor_clear(np.array([0.3]), config=AdmissibilityConfig(max_corridor_height_m=0.3))[0]


def test_rule_swept_volume_is_capacity_limited():
    g = np.array([0.05, 0.05 - 1e-9, 0.0, 50.0, np.nan])
    with np.errstate(invalid="ignore"):
        assert enough_swept_volume(g).tolist() == [True, False, False, True, False]
    # min(G, C) with C below the threshold: no swept volume can pass.
    small = AdmissibilityConfig(capacity_m3=0.04)
    assert not enough_swept_volume(np.array([50.0]), config=small)[0]
    a, q = legal()
    assert failing(a, with_(q, swept_volume_m3=np.array([0.049]))) == ["swept_volume"]
    assert failing(a, q, config=small) == ["swept_volume"]
    assert q.capacity_limited_volume(2.0) == pytest.approx([2.0])


def test_rule_entry_displacement_and_relocation():
    a, q = legal(3)
    # Previous entry (40, 25): 9 m is the limit, just beyond fails, 15 m fails.
    e = np.array([[40.0, 34.0], [40.0, 34.0 + 1e-6], [40.0, 40.0]])
    b = e + np.array([-4.0, 0.0])
    q2 = with_(q, e_xy=e, b_xy=b, c_xy=b + np.array([-3.5, 0.0]))
    assert entry_displacement_m(e, LATER) == pytest.approx([9.0, 9.0 + 1e-6, 15.0])
    rep = check(a, q2, LATER)
    assert rep.admissible.tolist() == [True, False, False]
    assert rep.violations(1) == ["entry_displacement"]
    # Lifted on the first scoop (d_e = 0 there) and after two consecutive low-volume scoops only.
    first = DecisionState(0, None, 0)
    assert entry_displacement_m(e, first).tolist() == [0.0, 0.0, 0.0]
    assert check(a, q2, first).admissible.all()
    assert not check(a, q2, DecisionState(5, PREV, 1)).admissible[2]
    assert check(a, q2, DecisionState(5, PREV, 2)).admissible.all()
    assert not relocation_allowed(DecisionState(5, PREV, 2), config=AdmissibilityConfig(relocation_streak=3))
    wide = AdmissibilityConfig(max_entry_displacement_m=12.0)
    assert entry_within_reach(np.array([12.0]), LATER, config=wide)[0]


def test_report_names_every_failed_rule():
    a = np.array([[2.0, 0, 0, 0, 0, 0, 0]])
    _, q = legal()
    q2 = with_(q, corridor_height_m=np.array([0.5]), swept_volume_m3=np.array([0.0]))
    rep = check(a, q2, LATER)
    assert rep.violations(0) == ["finite_in_range", "corridor", "swept_volume"]
    assert rep.first_violation(0) == "finite_in_range"
    assert rep.rejections() == {
        "finite_in_range": 1, "in_workspace": 0, "corridor": 1, "swept_volume": 1, "entry_displacement": 0
    }
    with pytest.raises(ValueError, match="2 actions but 1"):
        check(np.zeros((2, 7)), q, LATER)


def test_plan_quantities_from_plan_objects():
    @dataclasses.dataclass
    class Plan:
        e_xy: np.ndarray
        b_xy: np.ndarray
        c_xy: np.ndarray
        corridor_height_m: float
        swept_volume_m3: float

    plans = [Plan(np.array([1.0, 2.0]), np.array([3.0, 4.0]), np.array([5.0, 6.0]), 0.1 * k, 1.0 + k)
             for k in range(3)]
    q = PlanQuantities.from_plans(plans)
    assert q.e_xy.tolist() == [[1.0, 2.0]] * 3 and q.c_xy.tolist() == [[5.0, 6.0]] * 3
    assert q.corridor_height_m == pytest.approx([0.0, 0.1, 0.2])
    assert q.swept_volume_m3.tolist() == [1.0, 2.0, 3.0]
    assert len(PlanQuantities.from_plans([])) == 0


def test_distinctness_threshold():
    u = np.zeros(7)
    v = np.zeros(7)
    v[0] = DEFAULT_CONFIG.distinct_delta
    assert is_distinct(v, u[None])  # exactly delta apart is distinct
    assert not is_distinct(v * (1 - 1e-9), u[None])
    assert is_distinct(v, np.zeros((0, 7)))
    acts = np.zeros((5, 7))
    acts[1, 0] = 0.019  # too close to 0
    acts[2, 1] = 0.5
    acts[3, 1] = 0.51  # too close to 2
    acts[4, 2] = -0.5
    assert select_distinct(acts, np.ones(5, dtype=bool)) == [0, 2, 4]
    assert select_distinct(acts, np.array([False, True, True, True, True])) == [1, 2, 4]
    assert select_distinct(acts, np.ones(5, dtype=bool), limit=2) == [0, 2]
    assert select_distinct(acts, np.ones(5, dtype=bool), accepted=acts[[4]], limit=3) == [0, 2]
