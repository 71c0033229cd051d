"""Policy doubles for registry, node and loop tests: a zero-chunk policy and an entry-point stand-in."""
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


class FakeEntryPoint:
    """An ``importlib.metadata.EntryPoint`` stand-in that counts its loads."""

    def __init__(self, name: str, loaded: object, value: str = "") -> None:
        self.name, self.value, self.loaded, self.loads = name, value or f"fake.module:{name}", loaded, 0

    def load(self) -> object:
        self.loads += 1
        return self.loaded
