"""Fixtures of the planner tests: a small validation pile (never a test pile), tiny models."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="session")
def small_env_factory():
    from wam.datagen.minslope import MATERIALS, MinSlopeEnv, PileSpec, validation_configurations

    def make(*, max_scoops: int = 1600, residual_threshold: float = 0.10, small: bool = False):
        pile, material, seed = validation_configurations(2)[0]
        if small:
            # The smallest pile the generator accepts (500 m^3), same family and place.
            from dataclasses import replace

            pile = replace(pile, volume_m3=500.0)
            material = MATERIALS[next(iter(MATERIALS))]
        return MinSlopeEnv(
            pile, material, seed=seed, max_scoops=max_scoops, residual_threshold=residual_threshold
        ), seed

    assert PileSpec is not None
    return make


@pytest.fixture(scope="session")
def tiny_world_model():
    """A real (untrained, small) U-Net world model: its predictions are arbitrary but finite."""
    import torch

    from wam.datasets.torch_dataset import Normalization
    from wam.train.checkpoint import WorldModel
    from wam.train.config import TrainConfig
    from wam.train.models import build_model

    torch.manual_seed(0)
    net = build_model("unet", in_channels=6, widths=(8, 16, 32, 64, 128), seed=0)
    norm = Normalization((0.0,) * 6, (1.0,) * 6, 0.1, 6.0, 0.02)
    return WorldModel(net, TrainConfig(model="unet", roi_cells=50), norm, device="cpu")


@pytest.fixture(scope="session")
def untrained_proposal():
    import torch

    from wam.plan.diffusion import DiffusionConfig, ProposalModel

    torch.manual_seed(0)
    return ProposalModel(DiffusionConfig(), device="cpu")


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """Tiny networks: one thread is faster than two on a shared 2-core box, and deterministic."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def rng():
    return np.random.default_rng(0)
