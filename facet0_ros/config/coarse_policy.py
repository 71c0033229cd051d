"""coarse_policy parameters: the shared policy parameters, its 5–10 Hz rate, the camera frame age, the
execution horizon and the guidance scale."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from facet0_policy.interface import BackendConfig
from facet0_ros.config.policy import PolicyNodeConfig
from msg_schemas.params import param


@dataclass(frozen=True)
class CoarsePolicyConfig(PolicyNodeConfig):
    """coarse_policy settings."""

    image_max_age_s: float = param(0.2, "a camera view whose latest frame is older than this is stale: the node "
                                        "holds", unit="s", range=(0.02, 5.0))
    execution_horizon_s: float = param(0.0, "a new chunk only once the one in force has run this long (0: a new "
                                            "chunk at every decision); a learned chunk's first rows carry little "
                                            "motion, and replaced at 10 Hz they can stall the arm", unit="s",
                                       range=(0.0, 2.0))
    guidance_scale: float = param(0.0, "s of classifier-free guidance of a value-refined flow policy: the chunk's "
                                       "flow follows v_u + s (v_c - v_u), two branches per step (0: the unguided "
                                       "policy exactly, one branch)", range=(0.0, 10.0))

    def backend_config(self) -> BackendConfig:
        return dataclasses.replace(super().backend_config(), guidance_scale=self.guidance_scale)
