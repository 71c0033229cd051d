"""coarse_policy's core (no rclpy): when a decision is due, what it sends."""
from __future__ import annotations

import math

from facet0_policy.interface import (
    Policy,
    PolicyObservation,
)
from facet0_ros.config.coarse_policy import CoarsePolicyConfig
from facet0_ros.cores.policy import EXECUTE, PolicyDecision, hold, infer_or_hold

EPSILON_S = 1e-6  # a decision due exactly at the horizon's end (up to float error) publishes


class CoarsePolicyCore:
    """The coarse policy's rules, without ROS.

    Args:
        config: the node settings.
        backend: the policy.
    """

    def __init__(self, config: CoarsePolicyConfig, backend: Policy) -> None:
        self.config = config
        self.backend = backend
        self._chunk_s = -math.inf  # the stamp of the last chunk published

    def reset(self) -> None:
        """A new trial: the next decision publishes whatever the execution horizon."""
        self._chunk_s = -math.inf

    def step(self, observation: PolicyObservation) -> PolicyDecision:
        """Hold on a stale view, stale state or no sub-goal; within the execution horizon of the last chunk
        keep it ("execute", no chunk, not a hold); else the backend's chunk."""
        stale = observation.stale_views()
        if stale:
            ages = ", ".join(f"{v} {observation.image_age_s[v]:.3g} s" if math.isfinite(observation.image_age_s[v])
                             else f"{v} no frame" for v in stale)
            return hold(observation, f"images stale ({ages} > {self.config.image_max_age_s} s)")
        if not observation.state_valid:
            return hold(observation, f"kinematic state stale (> {self.config.state_max_age_s} s) or missing")
        if observation.subgoal is None:
            return hold(observation, "no sub-goal yet")
        if observation.time_s - self._chunk_s < self.config.execution_horizon_s - EPSILON_S:
            return PolicyDecision(None, observation.time_s, EXECUTE,
                                  f"the chunk of {self._chunk_s:.3f} s runs for {self.config.execution_horizon_s} s")
        decision = infer_or_hold(self.backend, observation, self.config.horizon, "infer")
        if decision.chunk is not None:
            self._chunk_s = decision.stamp_s
        return decision
