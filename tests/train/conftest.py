"""Fixtures of the trainer tests (the tiny stores come from the root conftest)."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_torch_thread():
    # The CI box has two cores shared with other jobs; one thread is faster and deterministic.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
