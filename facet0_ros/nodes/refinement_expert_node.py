"""refinement_expert: the refined chunk at 20 Hz; active on contact-critical sub-goals, pass-through otherwise.

Core (:class:`RefinementCore`, no rclpy). On a contact-critical sub-goal (align, place, push,
press) it is active: the backend infers a chunk from the latest observation, which carries the
coarse chunk advanced to now (``observation.coarse_chunk``; the scripted backend re-queries the
expert and ignores it; ``flow-refine`` corrects it from its own encoding of the wrist view); the
refined chunk keeps the coarse chunk's rows and stamp. It holds if the state or the wrench is
stale. Otherwise it passes the coarse chunk through: the rows already elapsed since its stamp are
dropped, the last row is repeated to keep H rows and the header is re-stamped with the due time of
the new row 0; it holds
if the coarse chunk is missing or older than ``coarse_max_age_s``. Node
(:class:`RefinementExpertNode`): subscribes ``/policy/coarse_chunk``, ``/arm/ee_pose``,
``/gripper/state``, ``/ft/wrench``, ``/task/subgoal``, ``/camera/wrist/image_raw`` (and the other views a
backend declares, ``BackendEntry.views``: the local actor's; ``/sim/expert_view`` for a privileged backend),
publishes ``/policy/refined_chunk``.
"""
from __future__ import annotations

import sys
from typing import Any, Mapping, Sequence

from facet0_policy.interface import (
    BackendRegistry,
    Policy,
)
from facet0_ros.config.refinement_expert import RefinementConfig
from facet0_ros.cores.policy import PolicyDecision, observation_config
from facet0_ros.cores.refinement_expert import RefinementCore, StampedChunk, refinement_views
from facet0_ros.observation import ObservationConfig, stamp_seconds
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.plumbing.policy_node import PolicyNode
from msg_schemas.params import schema_of
from msg_schemas.wire import COARSE_CHUNK, REFINED_CHUNK, decode_chunk
from msg_schemas.wire.camera import image_topic

NODE_NAME = "refinement_expert"


SCHEMA = schema_of(NODE_NAME, RefinementConfig)


class RefinementExpertNode(PolicyNode):
    """The refinement expert as a lifecycle node.

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
        backends: the backend registry (default: the installed packages').
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None,
                 backends: BackendRegistry | None = None) -> None:
        self._coarse: StampedChunk | None = None
        super().__init__(NODE_NAME, SCHEMA, RefinementConfig, REFINED_CHUNK,
                         context=context, parameter_overrides=parameter_overrides, backends=backends)

    def _make_core(self, config: RefinementConfig, backend: Policy) -> RefinementCore:
        return RefinementCore(config, backend)

    def _observation_config(self, config: RefinementConfig) -> ObservationConfig:
        return observation_config(config, image_max_age_s=config.image_max_age_s)

    def _subscribe_extra(self, config: RefinementConfig) -> list[Any]:
        cameras = [self._input(image_topic(view), lambda msg, v=view: self.assembler.on_image(v, msg))
                   for view in refinement_views(self.backend_entry)]
        return [self._input(COARSE_CHUNK, self._on_coarse_chunk, config.coarse_max_age_s), *cameras]

    def _extra_inputs(self, config: RefinementConfig) -> Mapping[str, float]:
        return {COARSE_CHUNK: config.coarse_max_age_s}

    def _on_coarse_chunk(self, msg: Any) -> float:
        self._coarse = StampedChunk(stamp_seconds(msg.header.stamp), decode_chunk(msg))  # ChunkError: dropped
        return self._coarse.stamp_s

    def _decide(self, now_s: float) -> PolicyDecision:
        return self.core.step(self.assembler.build(now_s), self._coarse)

    def _safe_stop(self) -> None:
        super()._safe_stop()
        self._coarse = None


def main(args: Sequence[str] | None = None) -> int:
    """``refinement_expert --ros-args --params-file params/refinement_expert.yaml``."""
    return run_node(SCHEMA, RefinementExpertNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
