"""What every refinement and adaptation test shares: small torch models on one thread."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def one_thread():
    """Small models on shared cores: one torch thread (two oversubscribe a loaded machine many times over: the
    critic's tests took 402 s instead of 13.5 s beside two evaluation workers)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
