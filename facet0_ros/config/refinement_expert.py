"""refinement_expert parameters: the shared policy parameters, its 20 Hz rate, the coarse chunk's and the wrist
frame's age."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config.policy import PolicyNodeConfig
from msg_schemas.params import param


@dataclass(frozen=True)
class RefinementConfig(PolicyNodeConfig):
    """refinement_expert settings."""

    rate_hz: float = param(20.0, "decision rate", unit="Hz", range=(10.0, 50.0))
    coarse_max_age_s: float = param(0.5, "a coarse chunk stamped longer ago than this is stale: pass-through holds",
                                    unit="s", range=(0.05, 3.0))
    image_max_age_s: float = param(0.2, "a wrist frame older than this is stale: a backend that reads the wrist view "
                                        "(flow-refine) holds", unit="s", range=(0.02, 5.0))
