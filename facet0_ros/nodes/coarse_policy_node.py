"""coarse_policy: the coarse action–wrench chunk (H=50 x 13) at 5–10 Hz from images, instruction, state and wrench
history.

Core (:class:`CoarsePolicyCore`, no rclpy): holds (no chunk) while a camera view is stale, the
kinematic state is stale or no sub-goal is known, else asks the backend for a chunk stamped at the
decision time; with an ``execution_horizon_s``, a decision within that long of the last chunk keeps
it running (mode "execute": no chunk, not a hold), as a chunked policy executes several rows of each
chunk before it re-plans. Node (:class:`CoarsePolicyNode`): subscribes the three camera views,
``/task/instruction``, ``/task/subgoal``, ``/arm/ee_pose``, ``/gripper/state``, ``/ft/wrench`` (and
``/sim/expert_view`` for a privileged backend), publishes ``/policy/coarse_chunk``.
"""
from __future__ import annotations

import sys
from typing import Any, Mapping, Sequence

from facet0_policy.interface import (
    BackendRegistry,
    Policy,
)
from facet0_ros.config.coarse_policy import CoarsePolicyConfig
from facet0_ros.cores.coarse_policy import CoarsePolicyCore
from facet0_ros.cores.policy import PolicyDecision, observation_config, observed_views
from facet0_ros.observation import (
    VIEWS,
    ObservationConfig,
)
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.plumbing.policy_node import PolicyNode
from msg_schemas.params import schema_of
from msg_schemas.wire import COARSE_CHUNK, INSTRUCTION
from msg_schemas.wire.camera import image_topic

NODE_NAME = "coarse_policy"
IMAGE_TOPICS = tuple(image_topic(view) for view in VIEWS)

SCHEMA = schema_of(NODE_NAME, CoarsePolicyConfig)


class CoarsePolicyNode(PolicyNode):
    """The coarse policy as a lifecycle node.

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
        backends: the backend registry (default: the installed packages').
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 backends: BackendRegistry | None = None) -> None:
        super().__init__(NODE_NAME, SCHEMA, CoarsePolicyConfig, COARSE_CHUNK,
                         context=context, parameter_overrides=parameter_overrides, backends=backends)

    def _make_core(self, config: CoarsePolicyConfig, backend: Policy) -> CoarsePolicyCore:
        return CoarsePolicyCore(config, backend)

    def _observation_config(self, config: CoarsePolicyConfig) -> ObservationConfig:
        return observation_config(config, image_max_age_s=config.image_max_age_s)

    def _subscribe_extra(self, config: CoarsePolicyConfig) -> list[Any]:
        images = [self._input(topic, lambda msg, view=view: self.assembler.on_image(view, msg),
                              config.image_max_age_s)
                  for view, topic in zip(VIEWS, IMAGE_TOPICS) if view in observed_views(self.backend_entry, VIEWS)]
        return [*images, self._input(INSTRUCTION, self.assembler.on_instruction)]

    def _extra_inputs(self, config: CoarsePolicyConfig) -> Mapping[str, float]:
        return {topic: config.image_max_age_s for view, topic in zip(VIEWS, IMAGE_TOPICS)
                if view in observed_views(self.backend_entry, VIEWS)}

    def _decide(self, now_s: float) -> PolicyDecision:
        return self.core.step(self.assembler.build(now_s))


def main(args: Sequence[str] | None = None) -> int:
    """``coarse_policy --ros-args --params-file params/coarse_policy.yaml``."""
    return run_node(SCHEMA, CoarsePolicyNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
