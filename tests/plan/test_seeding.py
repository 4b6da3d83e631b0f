from __future__ import annotations

import numpy as np
import pytest

from wam.plan.seeding import proposal_generator, proposal_seed


def test_seed_schedule_formula():
    assert proposal_seed(70_000, 0, 0) == 70_000
    assert proposal_seed(70_000, 3, 2) == 70_000 + 9176 * 3 + 7919 * 2
    seeds = {proposal_seed(1, t, r) for t in range(50) for r in range(8)}
    assert len(seeds) == 400  # no collisions over a realistic window


def test_same_seed_same_proposals(untrained_proposal):
    m = untrained_proposal
    z = np.zeros((300, 300))
    z[100:200, 100:200] = 3.0
    cond = m.condition(z, 0.7, 0.85)
    a = m.sample(cond, 16, generator=proposal_generator(5, 3, 1))
    b = m.sample(m.condition(z, 0.7, 0.85), 16, generator=proposal_generator(5, 3, 1))
    c = m.sample(cond, 16, generator=proposal_generator(5, 3, 2))
    assert a.shape == (16, 7)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 0.1
    assert np.all(np.abs(a) <= 1.0)


def test_fast_sampler_matches_diffusers_scheduler(untrained_proposal):
    """The precomputed ancestral sampler is DDPMScheduler.step with the same generator stream."""
    m = untrained_proposal
    # A perturbed network so eps is not ~0 (the output layer starts at zero).
    import torch

    with torch.no_grad():
        torch.manual_seed(1)
        m.net.out.weight.normal_(0.0, 0.3)
        m.net.out.bias.normal_(0.0, 0.3)
    try:
        z = np.random.default_rng(0).uniform(0, 4, size=(300, 300))
        fast = m.sample(m.condition(z, 0.4, 0.85), 8, generator=proposal_generator(9, 1, 0))
        ref = m.sample_with_scheduler(z, 0.4, 0.85, 8, generator=proposal_generator(9, 1, 0))
        np.testing.assert_allclose(fast, ref, atol=1e-4)
    finally:
        with torch.no_grad():
            m.net.out.weight.zero_()
            m.net.out.bias.zero_()


@pytest.mark.gpu
def test_cuda_graph_sampler_matches_eager():
    import torch

    from wam.plan.diffusion import DiffusionConfig, ProposalModel

    if not torch.cuda.is_available():
        pytest.skip("needs CUDA")
    torch.manual_seed(0)
    m = ProposalModel(DiffusionConfig(), device="cuda")
    with torch.no_grad():
        m.net.out.weight.normal_(0.0, 0.3)
    z = np.random.default_rng(0).uniform(0, 4, size=(300, 300))
    cond = m.condition(z, 0.5, 0.85)
    graph = m.sample(cond, 16, generator=proposal_generator(2, 3, 4))
    assert m.use_cuda_graph and 16 in m._graphs
    m.use_cuda_graph = False
    eager = m.sample(cond, 16, generator=proposal_generator(2, 3, 4))
    np.testing.assert_allclose(graph, eager, atol=1e-5)
