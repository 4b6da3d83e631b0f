"""A new group-disjoint split of an existing store, with its norm recomputed."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Sequence

import numpy as np

from wam.errors import InputError
from wam.schemas.splits import assign_group_splits, check_fractions
from wam.schemas.stats import compute_norm
from wam.schemas.store.writer import StoreWriter

__all__ = ["resplit"]

def resplit(
    path: str | os.PathLike, *, seed: int, fractions: Sequence[float] = (0.6, 0.2, 0.2), durable: bool = False
) -> dict[int, int]:
    """Draw a new group-disjoint split of an existing store and recompute its norm from the new train split.

    Holds the writer lock. The ``split`` array is rewritten in place, so a resplit killed midway leaves
    the attribute ``resplit_in_progress`` set (the validator reports it); running it again completes it.

    Returns:
        ``{episode_id: split_code}``.
    """
    try:
        fractions = check_fractions(fractions)
    except ValueError as err:
        raise InputError(f"{path}: {err}") from None
    w = StoreWriter.resume(path, durable=durable)
    try:
        attrs = dict(w._attrs)
        attrs["resplit_in_progress"] = True
        w._commit(attrs)
        ids = np.asarray(w._table["id"][: w.n_episodes])
        first = np.asarray(w._table["first_sample"][: w.n_episodes])
        counts = np.asarray(w._table["n_samples"][: w.n_episodes])
        assignment = assign_group_splits(ids.tolist(), seed=seed, fractions=fractions)
        codes = np.array([assignment[int(e)] for e in ids], dtype=np.uint8)
        split = np.zeros(w.n_samples, dtype=np.uint8)
        for f, c, code in zip(first.tolist(), counts.tolist(), codes.tolist(), strict=True):
            split[f : f + c] = code
        if w.n_samples:
            w._arrays["split"][: w.n_samples] = split
        if w.n_episodes:
            w._table["split"][: w.n_episodes] = codes

        def read_block(name, a, b):
            return w._arrays[name][a:b]

        norm, acc = compute_norm(
            read_block,
            w.n_samples,
            split == 0,
            bucket_capacity_m3=attrs["bucket_capacity_m3"],
            tau_h_m=attrs["tau_h_m"],
            block=w._arrays["height"].chunks[0],
        )
        attrs = dict(w._attrs)
        attrs.pop("resplit_in_progress", None)
        attrs["split"] = {"seed": int(seed), "fractions": list(fractions), "method": "assign_group_splits"}
        attrs["norm"], attrs["norm_accumulator"] = norm, acc.to_dict()
        w._commit(attrs)
        w._acc = acc
        return {int(e): int(c) for e, c in zip(ids.tolist(), codes.tolist(), strict=True)}
    finally:
        with contextlib.suppress(Exception):
            w.close()
