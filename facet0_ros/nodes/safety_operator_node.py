"""safety_operator: the row of the refined chunk due now, made safe by S_task, as the controller's only target.

Core (:class:`ChunkExecutor`, no rclpy): holds the latest valid chunk, picks the row due now
(``floor((now - stamp) / row_period)``; only its first seven columns), and steps the
``SafetyOperator`` once per decision with the measured TCP state and the sub-goal's
``contact_critical``. A chunk whose rows have all passed is expired: nothing new is issued and the
controller keeps the last safe target. Node (:class:`SafetyOperatorNode`): subscribes
``/policy/refined_chunk``, ``/arm/ee_pose``, ``/gripper/state``, ``/task/subgoal``, ``/task/trial``;
publishes ``/safety/target`` (header stamp = the chunk's stamp, the observation time) and
``/safety/events`` (one DiagnosticStatus per intervention). A malformed chunk (names, shape, timing,
NaN) is rejected and logged, and reported on ``/safety/events`` as ``rejected_chunk``.

Protective stop: ``/safety/stop`` (Trigger) latches a stop, ``/safety/reset`` clears it; each change is
published on the latched ``/safety/stop_state`` (also once at configure, released). Both are served
once configured, active or not. The node raises the stop itself (cause ``ft_fault``) when no usable
``/ft/wrench`` has arrived for ``ft_loss_stop_s`` during a contact-critical sub-goal (checked on every
``/arm/ee_pose``, :class:`~facet0_ros.safety.wrench_watch.WrenchWatch`); that stop's reset is refused
until the stream is back. While stopped no target is issued: every chunk is withheld (a
``protective_stop`` event each), and the controller holds the measured pose on the stop state alone.
The reset forgets the chunk and the safe reference, so the next chunk resumes from the measured state.
"""
from __future__ import annotations

import math
import sys
from typing import Any, Mapping, Sequence

import numpy as np

from facet0_ros.config.safety_operator import SafetyOperatorNodeConfig
from facet0_ros.cores.safety_operator import NODE_NAME, ChunkExecutor, events_to_msg, measured_state
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode, run_node
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.safety.safety_operator import SafetyEvent, SafetyOperator
from facet0_ros.safety.wrench_watch import WrenchWatch
from msg_schemas.contract import load_contract
from msg_schemas.params import schema_of
from msg_schemas.wire import (
    REFINED_CHUNK,
    STOP_FT_FAULT,
    STOP_REQUESTED,
    STOP_RESET_SERVICE,
    STOP_SERVICE,
    STOP_STATE,
    SUBGOAL,
    TRIAL,
    ChunkError,
    StopState,
    decode_chunk,
    decode_subgoal,
    encode_stop_state,
    encode_target,
)

CHUNK = REFINED_CHUNK
EE_POSE = "/arm/ee_pose"
GRIPPER_STATE = "/gripper/state"
TARGET = "/safety/target"
EVENTS = "/safety/events"
WRENCH = "/ft/wrench"

SCHEMA = schema_of(NODE_NAME, SafetyOperatorNodeConfig)


def _seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class SafetyOperatorNode(DriverNode):
    """The safety operator as a lifecycle node.

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None) -> None:
        self.core: ChunkExecutor | None = None
        super().__init__(NODE_NAME, SCHEMA, SafetyOperatorNodeConfig, "decision_rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _configure(self, config: SafetyOperatorNodeConfig) -> None:
        layout = load_contract().chunk_layout
        self.core = ChunkExecutor(SafetyOperator(config.safety()), layout.row_period_s, layout.executable_columns,
                                  1.0 / config.decision_rate_hz)
        self.rejected_chunks = 0
        self.missing_state = 0
        self._pose: tuple[np.ndarray, np.ndarray, float] | None = None  # (p, q xyzw, received s)
        self._width: tuple[float, float] | None = None  # (m, received s)
        self._contact_critical = False
        self._subgoal_verb = ""
        self.wrench_watch = WrenchWatch(config.ft_loss_stop_s)
        self._cause = STOP_REQUESTED
        self._target = topics.create_publisher(self, TARGET)
        self._events = topics.create_publisher(self, EVENTS)
        # the stop works in any state once configured: its state is not a lifecycle publisher
        self._stop_state = topics.create_publisher(self, STOP_STATE, managed=False)
        self._stops = 0
        self._publish_stop_state("configured")
        self._services = [topics.create_service(self, STOP_SERVICE, self._on_stop),
                          topics.create_service(self, STOP_RESET_SERVICE, self._on_reset)]
        self._inputs = [
            topics.create_subscription(self, CHUNK, self._on_chunk),
            topics.create_subscription(self, EE_POSE, self._on_pose),
            topics.create_subscription(self, GRIPPER_STATE, self._on_gripper),
            topics.create_subscription(self, SUBGOAL, self._on_subgoal),
            topics.create_subscription(self, TRIAL, self._on_trial),
            topics.create_subscription(self, WRENCH, lambda _msg: self.wrench_watch.on_wrench(now_seconds(self))),
        ]

    def _on_config_change(self, config: SafetyOperatorNodeConfig) -> None:
        if self.core is not None:
            self.wrench_watch.limit_s = config.ft_loss_stop_s

    def _monitored_inputs(self, config: SafetyOperatorNodeConfig) -> Mapping[str, float]:
        return {EE_POSE: config.state_timeout_s, GRIPPER_STATE: config.state_timeout_s}

    def _diagnostic_values(self) -> Mapping[str, Any]:
        core = self.core
        return {"steps": core.steps, "rejected_chunks": self.rejected_chunks, "expired_steps": core.expired_steps,
                "missing_state": self.missing_state, "protective_stop": core.stopped, "protective_stops": self._stops,
                "withheld_chunks": core.withheld_chunks} if core else {}

    def _publish_stop_state(self, reason: str) -> None:
        state = StopState(self.core.stopped, reason, now_seconds(self), self._stops, self._cause)
        self._stop_state.publish(to_msg(encode_stop_state(state, NODE_NAME)))

    def _publish_events(self, events: Sequence[SafetyEvent]) -> None:
        self._events.publish(events_to_msg(events, self.get_clock().now().to_msg()))

    def _on_stop(self, request: Any, response: Any) -> Any:
        """``/safety/stop``: latch the stop (idempotent: a second stop only says so)."""
        if self.core.stopped:
            response.success, response.message = True, f"already stopped (stop {self._stops})"
            return response
        self._raise_stop(STOP_REQUESTED, f"requested on {STOP_SERVICE}", float(self._stops + 1))
        response.success, response.message = True, f"stopped (stop {self._stops})"
        return response

    def _raise_stop(self, cause: str, reason: str, requested: float, applied: float = math.nan) -> None:
        """Latch the stop: publish the state and a ``protective_stop`` event whose field names the cause."""
        self._stops += 1
        self._cause = cause
        self.core.stop()
        self._publish_stop_state(reason)
        self._publish_events([SafetyEvent("protective_stop", cause if cause != STOP_REQUESTED else "requested",
                                          requested, applied)])
        self.get_logger().warning(f"protective stop {self._stops} ({reason}): no target until {STOP_RESET_SERVICE}")

    def _watch_wrench(self, now_s: float) -> None:
        """Raise the ft_fault stop once the wrench has been missing past ft_loss_stop_s on a contact-critical
        sub-goal (events: requested = s missing, applied = the limit)."""
        if not self.active or self.core.stopped:
            return
        loss = self.wrench_watch.check(now_s, self._contact_critical, self._subgoal_verb)
        if loss is not None:
            self._raise_stop(STOP_FT_FAULT, loss.reason, loss.missing_s, loss.limit_s)

    def _on_reset(self, request: Any, response: Any) -> Any:
        """``/safety/reset``: clear the stop; the next chunk resumes from the measured state."""
        response.success = True
        if not self.core.stopped:
            response.message = "not stopped"
            return response
        now_s = now_seconds(self)
        if self._cause == STOP_FT_FAULT and not self.wrench_watch.stream_back(now_s):
            response.success = False
            response.message = (f"the F/T stream is still missing ({self.wrench_watch.missing_s(now_s):.3g} s): "
                                f"the {STOP_FT_FAULT} stop holds")
            return response
        self.core.release()
        self._publish_stop_state(f"reset on {STOP_RESET_SERVICE}")
        self._publish_events([SafetyEvent("protective_stop_reset", "reset", float(self._stops), math.nan)])
        self.get_logger().info(f"protective stop {self._stops} cleared")
        response.message = "released"
        return response

    def _on_chunk(self, msg: Any) -> None:
        if not self.active:
            return
        try:
            chunk = decode_chunk(msg)
        except ChunkError as error:
            self.rejected_chunks += 1
            self.get_logger().error(f"rejected {CHUNK}: {error}; the previous safe target holds",
                                    throttle_duration_sec=1.0)
            self._events.publish(events_to_msg([SafetyEvent("rejected_chunk", str(error), math.nan, math.nan)],
                                               self.get_clock().now().to_msg()))
            return
        if not self.core.set_chunk(chunk, _seconds(msg.header.stamp)):
            self._publish_events([SafetyEvent("protective_stop", "chunk", float(self.core.withheld_chunks), math.nan)])
            return
        self._chunk_stamp = msg.header.stamp
        self._decide(now_seconds(self))

    def _step(self, now_s: float) -> None:
        if self.core.due(now_s):
            self._decide(now_s)

    def _decide(self, now_s: float) -> None:
        state = self._state(now_s)
        if state is None:
            self.missing_state += 1
            return
        output = self.core.step(now_s, state, self._contact_critical)
        if output is None:
            return
        self._target.publish(to_msg(encode_target(output.target), stamp=self._chunk_stamp))
        if output.events:
            self._events.publish(events_to_msg(output.events, self.get_clock().now().to_msg()))

    def _state(self, now_s: float) -> np.ndarray | None:
        timeout = self.config.state_timeout_s
        if self._pose is None or self._width is None:
            return None
        if now_s - self._pose[2] > timeout or now_s - self._width[1] > timeout:
            return None
        return measured_state(self._pose[0], self._pose[1], self._width[0])

    def _on_pose(self, msg: Any) -> None:
        now_s = now_seconds(self)
        p, q = msg.pose.position, msg.pose.orientation
        self._pose = (np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w]), now_s)
        self.monitor.input_received(EE_POSE, now_s)
        self._watch_wrench(now_s)

    def _on_gripper(self, msg: Any) -> None:
        now_s = now_seconds(self)
        self._width = (float(msg.position[0]), now_s)
        self.monitor.input_received(GRIPPER_STATE, now_s)

    def _on_subgoal(self, msg: Any) -> None:
        try:
            subgoal = decode_subgoal(msg).subgoal
            self._contact_critical, self._subgoal_verb = subgoal.contact_critical, subgoal.verb
        except ValueError as error:
            self.get_logger().error(f"{SUBGOAL}: {error}")

    def _on_trial(self, msg: Any) -> None:
        if msg.name == "start" and self.core is not None:
            self.core.reset()
            self.wrench_watch.arm(now_seconds(self))

    def _safe_stop(self) -> None:
        if self.core is not None:
            self.core.reset()

    def _cleanup(self) -> None:
        for subscription in self._inputs:
            self.destroy_subscription(subscription)
        self.destroy_lifecycle_publisher(self._target)
        self.destroy_lifecycle_publisher(self._events)
        self.destroy_publisher(self._stop_state)
        for service in self._services:
            self.destroy_service(service)
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``safety_operator --ros-args --params-file params/safety_operator.yaml``."""
    return run_node(SCHEMA, SafetyOperatorNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
