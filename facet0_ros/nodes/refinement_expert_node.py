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

import dataclasses
import sys
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from facet0_policy.interface import (
    BackendEntry,
    BackendRegistry,
    Policy,
    PolicyObservation,
    advance_chunk,
    elapsed_rows,
)
from facet0_ros.config.refinement_expert import RefinementConfig
from facet0_ros.observation import ObservationConfig, stamp_seconds
from facet0_ros.plumbing.lifecycle import run_node
from facet0_ros.plumbing.policy_node import (
    PolicyDecision,
    PolicyNode,
    hold,
    infer_or_hold,
    observation_config,
)
from msg_schemas.contract import load_contract
from msg_schemas.params import schema_of
from msg_schemas.wire import COARSE_CHUNK, REFINED_CHUNK, decode_chunk
from msg_schemas.wire.camera import image_topic

NODE_NAME = "refinement_expert"
REFINEMENT_VIEW = "wrist"  # the view the refinement node subscribes (a learned refinement encodes it itself)


def refinement_views(entry: BackendEntry | None) -> tuple[str, ...]:
    """The camera views the refinement slot subscribes for its backend: the wrist view and those it declares."""
    return tuple(dict.fromkeys((REFINEMENT_VIEW, *(entry.views if entry is not None else ()))))

SCHEMA = schema_of(NODE_NAME, RefinementConfig)


@dataclass(frozen=True)
class StampedChunk:
    """A received chunk: (H, 13) rows and the due time of row 0, s."""

    stamp_s: float
    chunk: np.ndarray


class RefinementCore:
    """The refinement expert's rules, without ROS.

    Args:
        config: the node settings.
        backend: the refinement policy.
        row_period_s: s between chunk rows (the contract's).
    """

    def __init__(self, config: RefinementConfig, backend: Policy,
                 row_period_s: float | None = None) -> None:
        self.config = config
        self.backend = backend
        self.row_period_s = row_period_s or load_contract().chunk_layout.row_period_s

    def reset(self) -> None:
        """A new trial: nothing to forget (every decision reads only its observation and the coarse chunk)."""

    def advanced(self, coarse: StampedChunk | None, now_s: float) -> StampedChunk | None:
        """The coarse chunk with its elapsed rows dropped, re-stamped; None if missing or stale."""
        if coarse is None or now_s - coarse.stamp_s > self.config.coarse_max_age_s:
            return None
        rows = elapsed_rows(coarse.stamp_s, now_s, self.row_period_s)
        if rows >= coarse.chunk.shape[0]:
            return None
        return StampedChunk(coarse.stamp_s + rows * self.row_period_s, advance_chunk(coarse.chunk, rows))

    def step(self, observation: PolicyObservation, coarse: StampedChunk | None) -> PolicyDecision:
        """Refine on a contact-critical sub-goal, else pass the coarse chunk through; hold on stale inputs."""
        if observation.subgoal is None:
            return hold(observation, "no sub-goal yet")
        current = self.advanced(coarse, observation.time_s)
        if observation.subgoal.contact_critical:
            return self._refine(observation, current)
        if current is None:
            return hold(observation, f"coarse chunk missing or older than {self.config.coarse_max_age_s} s")
        return PolicyDecision(current.chunk, current.stamp_s, "pass_through")

    def _refine(self, observation: PolicyObservation, current: StampedChunk | None) -> PolicyDecision:
        if not observation.state_valid:
            return hold(observation, f"kinematic state stale (> {self.config.state_max_age_s} s) or missing")
        if not observation.wrench_mask[-1]:
            return hold(observation, f"wrench stale (no sample within {self.config.wrench_max_gap_s} s of the "
                                     "latest tick)")
        refined_input = dataclasses.replace(observation, coarse_chunk=current.chunk if current else None)
        decision = infer_or_hold(self.backend, refined_input, self.config.horizon, "refine")
        if decision.chunk is None or current is None:
            return decision
        # a refined chunk keeps the rows of the coarse chunk it refines: its row 0 is due when theirs is
        return dataclasses.replace(decision, stamp_s=current.stamp_s)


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
