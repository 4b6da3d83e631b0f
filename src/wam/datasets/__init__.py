"""wam.datasets: the world model's input channels and the torch datasets over a sample store.

- :mod:`wam.datasets.channels`: input channels and the paper's ablation subsets (no torch).
- :mod:`wam.datasets.torch_dataset`: resident and streaming splits, balanced sampling (torch), imported
  explicitly by training code.

Splits and normalization statistics belong to the store: :mod:`wam.schemas.splits`,
:mod:`wam.schemas.stats`.
"""

from __future__ import annotations

__all__: list[str] = []
