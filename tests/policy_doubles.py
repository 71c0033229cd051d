"""A policy that needs nothing and returns a zero chunk: for registry and node tests."""
from __future__ import annotations

import numpy as np

from facet0_policy.interface import BackendConfig, PolicyObservation


class ZeroPolicy:
    """Keeps the config it was built from (tests read it back) and returns an all-zero (H, 13) chunk."""

    def __init__(self, config: BackendConfig) -> None:
        self.config = config

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        return np.zeros((self.config.horizon, 13))

    def reset(self) -> None:
        """Nothing to forget."""
