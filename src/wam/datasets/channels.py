"""The paper's input-ablation subsets of the channels :data:`wam.schemas.stats.CHANNELS` (no torch needed)."""

from __future__ import annotations

from wam.errors import InputError

__all__ = ["INPUT_SETS", "channel_indices"]

# The paper's input ablation (Figure 3): H height, N the three normals, A the action maps
# (sweep and dig depth). Channel order stays the full model's order.
INPUT_SETS: dict[str, tuple[int, ...]] = {
    "H": (0,),
    "H+N": (0, 1, 2, 3),
    "H+A": (0, 4, 5),
    "H+N+A": (0, 1, 2, 3, 4, 5),
}


def channel_indices(inputs: str) -> tuple[int, ...]:
    """Channel indices (into :data:`wam.schemas.stats.CHANNELS`) of an input subset name such as ``"H+A"``."""
    key = inputs.replace(" ", "").upper()
    if key not in INPUT_SETS:
        raise InputError(f"unknown input set {inputs!r}: expected one of {', '.join(INPUT_SETS)}")
    return INPUT_SETS[key]
