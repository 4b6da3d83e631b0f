"""wam.datasets: group-disjoint splits and normalization statistics (numpy only, no torch here).

The torch datasets live in :mod:`wam.datasets.torch_dataset`, imported explicitly by training code.
"""

from __future__ import annotations

from wam.datasets.normalization import CHANNELS, NormAccumulator, compute_norm
from wam.datasets.splits import assign_group_splits, split_code, split_of_group

__all__ = [
    "CHANNELS",
    "NormAccumulator",
    "assign_group_splits",
    "compute_norm",
    "split_code",
    "split_of_group",
]
