"""wam.train: world models f(H, n, m, d) -> (delta_h, V), their trainer, metrics and tables.

Importing this package does not import torch; ``wam.train.models`` (the architecture registry) does.
"""

from __future__ import annotations

__all__: list[str] = []
