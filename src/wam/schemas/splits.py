"""Group-disjoint train/val/test splits, seeded (numpy only).

The grouping unit is the ``episode`` array of a store (an episode, a pile, a log sequence or a loading
event): every sample of a group lands in the same split, so a validation or test group never
contributes a training sample.

Two ways to draw a split, both deterministic:

- :func:`assign_group_splits` when all groups are known (``resplit``, converters): a seeded shuffle then
  counts proportional to ``fractions``, each split non-empty whenever there are at least three groups.
- :func:`split_of_group` when groups arrive one at a time (the writer): a seeded hash of the group id,
  independent of arrival order and of how many workers generated the data.
"""

from __future__ import annotations

from collections.abc import Hashable, Iterable, Sequence

import numpy as np

from wam.schemas.sample import SPLIT_NAMES

__all__ = ["assign_group_splits", "check_fractions", "split_code", "split_of_group"]


def check_fractions(fractions: Sequence[float]) -> tuple[float, float, float]:
    """Validate ``(train, val, test)`` fractions: three non-negative numbers summing to 1."""
    f = tuple(float(x) for x in fractions)
    if len(f) != 3 or any(not np.isfinite(x) or x < 0 for x in f) or abs(sum(f) - 1.0) > 1e-6:
        raise ValueError(
            f"split fractions must be three non-negative numbers summing to 1, got {fractions!r}"
        )
    return f  # type: ignore[return-value]


def split_code(split: int | str) -> int:
    """0/1/2 from a split code or name (``"train"``, ``"val"``, ``"test"``)."""
    if isinstance(split, str):
        if split not in SPLIT_NAMES:
            raise ValueError(f"unknown split {split!r}; expected one of {SPLIT_NAMES}")
        return SPLIT_NAMES.index(split)
    code = int(split)
    if code not in (0, 1, 2):
        raise ValueError(f"split code must be 0 (train), 1 (val) or 2 (test), got {split!r}")
    return code


def split_of_group(group: int, *, seed: int, fractions: Sequence[float] = (0.6, 0.2, 0.2)) -> int:
    """Split code of one integer group id, from a seeded hash (order-independent)."""
    f = check_fractions(fractions)
    u = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(group) & 0xFFFFFFFFFFFF, 0x5EED]).random()
    if u < f[0]:
        return 0
    return 1 if u < f[0] + f[1] else 2


def assign_group_splits(
    groups: Iterable[Hashable], *, seed: int, fractions: Sequence[float] = (0.6, 0.2, 0.2)
) -> dict[Hashable, int]:
    """Assign each distinct group to a split: ``{group: 0|1|2}``.

    The groups are sorted (so the input order does not matter), shuffled with ``seed`` and cut into
    consecutive runs whose sizes are the fractions of the group count rounded by largest remainder.
    With at least three groups, every split whose fraction is positive gets at least one group.
    """
    f = check_fractions(fractions)
    unique = sorted(set(groups))
    n = len(unique)
    if n == 0:
        return {}
    order = np.random.default_rng(int(seed)).permutation(n)
    raw = np.array(f) * n
    counts = np.floor(raw).astype(int)
    # Largest remainder rounding keeps the total at n.
    for i in np.argsort(-(raw - counts), kind="stable")[: n - counts.sum()]:
        counts[i] += 1
    if n >= 3:
        for i in range(3):
            if f[i] > 0 and counts[i] == 0:
                # Take the group from the largest split so none becomes empty.
                counts[int(np.argmax(counts))] -= 1
                counts[i] += 1
    codes = np.repeat(np.arange(3), counts)
    return {unique[int(j)]: int(codes[k]) for k, j in enumerate(order)}
