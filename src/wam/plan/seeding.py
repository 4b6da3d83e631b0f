"""The evaluation seed schedule of the diffusion proposals (paper: "Diffusion Action Proposal").

For episode seed ``xi_e``, scoop index ``t`` and resampling round ``r`` the sampling seed is
``xi_e + 9176 t + 7919 r``. It controls both the initial Gaussian noise and the noise injected during
the reverse diffusion, and is shared by every policy that samples the DDPM (Diffusion-direct and WAM),
so a paired comparison sees the same proposals until the executed actions diverge.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ROUND_STRIDE", "SCOOP_STRIDE", "proposal_generator", "proposal_seed", "rng_for"]

SCOOP_STRIDE = 9176
ROUND_STRIDE = 7919


def proposal_seed(episode_seed: int, scoop_index: int, round_index: int) -> int:
    """The sampling seed ``xi_e + 9176 t + 7919 r`` (a non-negative Python int)."""
    if scoop_index < 0 or round_index < 0:
        raise ValueError(f"scoop_index and round_index must be >= 0, got {scoop_index}, {round_index}")
    return int(episode_seed) + SCOOP_STRIDE * int(scoop_index) + ROUND_STRIDE * int(round_index)


def proposal_generator(episode_seed: int, scoop_index: int, round_index: int):
    """A CPU ``torch.Generator`` seeded by the schedule.

    The noise is always drawn on the CPU and then moved to the model's device, so a GPU run and a CPU
    run of the same episode see the same proposals (up to floating-point differences of the network).
    """
    import torch

    gen = torch.Generator(device="cpu")
    gen.manual_seed(proposal_seed(episode_seed, scoop_index, round_index))
    return gen


def rng_for(episode_seed: int, scoop_index: int, round_index: int = 0) -> np.random.Generator:
    """A numpy generator on the same schedule (the geometric pool and other non-torch randomness)."""
    return np.random.default_rng(proposal_seed(episode_seed, scoop_index, round_index))
