"""The ``passthrough`` backend for the refinement slot: the coarse chunk, unrefined (the refinement ablation).

On a free-space sub-goal the refinement core passes the coarse chunk through itself and never asks
its backend; on a contact-critical one it asks the backend with ``observation.coarse_chunk`` set to
the coarse chunk advanced to the decision (its elapsed rows dropped, the last row repeated), or None
when that chunk is missing or older than ``coarse_max_age_s``. This backend returns that chunk as it
is, and raises :class:`MissingInput` without one, so the node holds exactly where the core's own
pass-through holds. One difference remains, the core's: its own pass-through stamps the chunk with
the due time of the advanced row 0, while an inferred chunk is stamped with the decision time,
which is later by less than one row period (1/15 s).
"""
from __future__ import annotations

import numpy as np

from facet0_policy.interface.backend import BackendConfig, BackendEntry, MissingInput
from facet0_policy.interface.observation import PolicyObservation


class PassThroughBackend:
    """Returns ``observation.coarse_chunk`` (a copy); no weights, no state.

    Args:
        config: only checked: a non-empty ``checkpoint`` is refused (there are no weights).
    """

    def __init__(self, config: BackendConfig) -> None:
        if config.checkpoint:
            raise ValueError(f"BackendConfig.checkpoint = {config.checkpoint!r}: the passthrough backend has no "
                             "weights; leave checkpoint empty")
        self.config = config

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        if observation.coarse_chunk is None:
            raise MissingInput("the passthrough backend needs the coarse chunk (/policy/coarse_chunk), missing or "
                               "stale")
        return observation.coarse_chunk.copy()

    def reset(self) -> None:
        """Nothing to forget."""


# The entry point of the facet0.policy_backends group (setup.cfg).
PASSTHROUGH = BackendEntry(PassThroughBackend, cameras=False,
                           description="the refinement slot's pass-through: the coarse chunk advanced to the decision, "
                                       "unrefined")
