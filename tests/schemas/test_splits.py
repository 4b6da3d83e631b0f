"""Group-disjoint, seeded splits."""

from __future__ import annotations

import numpy as np
import pytest

from wam.schemas.sample import SPLIT_NAMES
from wam.schemas.splits import assign_group_splits, split_code, split_of_group


def test_every_group_gets_one_split_and_fractions_are_respected():
    groups = np.repeat(np.arange(100), 7)  # samples of 100 episodes
    assignment = assign_group_splits(groups.tolist(), seed=3, fractions=(0.6, 0.2, 0.2))
    assert set(assignment) == set(range(100))
    counts = np.bincount(list(assignment.values()), minlength=3)
    assert counts.tolist() == [60, 20, 20]
    per_sample = np.array([assignment[g] for g in groups])
    for g in range(100):  # group-disjoint: a group never straddles two splits
        assert np.unique(per_sample[groups == g]).size == 1


def test_deterministic_and_order_independent():
    groups = list(range(40))
    a = assign_group_splits(groups, seed=11)
    b = assign_group_splits(groups[::-1], seed=11)
    c = assign_group_splits(groups, seed=12)
    assert a == b
    assert a != c


@pytest.mark.parametrize("n", [3, 4, 5, 7])
def test_small_group_counts_leave_no_split_empty(n):
    for seed in range(20):
        assert set(assign_group_splits(range(n), seed=seed, fractions=(0.8, 0.1, 0.1)).values()) == {0, 1, 2}


def test_hash_split_is_per_group_and_seeded():
    codes = [split_of_group(g, seed=0) for g in range(2000)]
    assert codes == [split_of_group(g, seed=0) for g in range(2000)]
    frac = np.bincount(codes, minlength=3) / len(codes)
    np.testing.assert_allclose(frac, [0.6, 0.2, 0.2], atol=0.04)  # 3 sigma of a binomial at n=2000
    assert codes != [split_of_group(g, seed=1) for g in range(2000)]


def test_split_codes_and_bad_fractions():
    assert [split_code(n) for n in SPLIT_NAMES] == [0, 1, 2]
    with pytest.raises(ValueError):
        split_code("holdout")
    with pytest.raises(ValueError):
        assign_group_splits(range(5), seed=0, fractions=(0.5, 0.5, 0.5))
