"""task_supervisor: the trial lifecycle: reset, instruction, sub-goal chain, tare after a pick, timeout, results.

Core (:class:`TaskSupervisorCore`, no rclpy): the trial state machine. It starts a trial once the
cell has reset (its ``/sim/task_frames`` carry the new reset id), advances the sub-goal when the
judge reports the one in force complete, asks for a tare when a pick completes, and ends the trial
on chain completion, a timeout, an abort or a protective stop raised on a lost F/T wrench
(``/safety/stop_state`` with cause ``ft_fault``: reason ``ft_fault``), with the judge's metrics as the result.
Node (:class:`TaskSupervisorNode`): services ``start_trial`` / ``abort_trial`` (std_srvs/Trigger),
publishes ``/task/instruction`` and ``/task/subgoal`` (latched) and ``/task/trial`` events, calls
``/cell_sim/reset_trial`` and ``/ft_driver/tare``.
The ``/task/*`` and ``/sim/task_frames`` payloads and their codecs are in :mod:`msg_schemas.wire`.
"""
from __future__ import annotations

import sys
from typing import Any, Mapping, Sequence

from std_srvs.srv import Trigger

from facet0_ros.config.task_supervisor import TaskSupervisorConfig
from facet0_ros.cores.task_supervisor import SupervisorActions, TaskSupervisorCore, supervisor_messages
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode, run_node
from msg_schemas.params import schema_of
from msg_schemas.wire import (
    ABORT_SERVICE,
    INSTRUCTION,
    JUDGE,
    RESET_SERVICE,
    START_SERVICE,
    STOP_STATE,
    SUBGOAL,
    TARE_SERVICE,
    TASK_FRAMES,
    TRIAL,
    decode_judge,
    decode_reset_reply,
    decode_stop_state,
    decode_task_frames,
)

NODE_NAME = "task_supervisor"


SCHEMA = schema_of(NODE_NAME, TaskSupervisorConfig)


class TaskSupervisorNode(DriverNode):
    """The supervisor as a lifecycle node (its loop is the timeout check).

    Args:
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(self, *, context: Any = None, parameter_overrides: Mapping[str, Any] | None = None) -> None:
        self.core: TaskSupervisorCore | None = None
        super().__init__(NODE_NAME, SCHEMA, TaskSupervisorConfig, "check_rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _configure(self, config: TaskSupervisorConfig) -> None:
        self.core = TaskSupervisorCore(config)
        self._instruction = topics.create_publisher(self, INSTRUCTION)
        self._subgoal = topics.create_publisher(self, SUBGOAL)
        self._trial = topics.create_publisher(self, TRIAL)
        self._inputs = [topics.create_subscription(self, JUDGE, self._on_judge),
                               topics.create_subscription(self, TASK_FRAMES, self._on_task_frames),
                               topics.create_subscription(self, STOP_STATE, self._on_stop_state)]
        self._servers = [topics.create_service(self, START_SERVICE, self._on_start),
                          topics.create_service(self, ABORT_SERVICE, self._on_abort)]
        self._reset_client = topics.create_client(self, RESET_SERVICE)
        self._tare_client = topics.create_client(self, TARE_SERVICE)
        self.tare_requests = 0

    def _on_config_change(self, config: TaskSupervisorConfig) -> None:
        if self.core is not None:
            self.core.config = config

    def _diagnostic_values(self) -> Mapping[str, Any]:
        core = self.core
        return {"state": core.state, "trial": core.trial, "subgoal_index": core.subgoal_index,
                "trials_finished": len(core.records)} if core else {}

    def _step(self, now_s: float) -> None:
        self._apply(self.core.check_timeout(now_s))

    def _on_start(self, request: Any, response: Any) -> Any:
        if not self.active:
            response.success, response.message = False, f"{NODE_NAME} is not active"
            return response
        if not self._reset_client.service_is_ready():
            response.success, response.message = False, f"{RESET_SERVICE} is not available (is cell_sim running?)"
            return response
        error = self.core.request_start()
        if error is not None:
            response.success, response.message = False, error
            return response

        self._reset_client.call_async(Trigger.Request()).add_done_callback(self._on_reset_response)
        response.success, response.message = True, f"trial {self.core.trial} starting"
        return response

    def _on_reset_response(self, future: Any) -> None:
        result = future.result()
        if result is None or not result.success:
            self.get_logger().error(f"{RESET_SERVICE} failed: {getattr(result, 'message', 'no response')}")
            self.core.reset_failed()
            return
        try:
            reply = decode_reset_reply(result.message)
        except ValueError as error:
            self.get_logger().error(f"{RESET_SERVICE}: {error}")
            self.core.reset_failed()
            return
        self._apply(self.core.reset_done(reply.reset_id, now_seconds(self)))

    def _on_abort(self, request: Any, response: Any) -> Any:
        actions = self.core.abort(now_seconds(self)) if self.core is not None else None
        if actions is None:
            response.success, response.message = False, "no trial under way"
            return response
        self._apply(actions)
        response.success, response.message = True, f"trial {self.core.trial} aborted"
        return response

    def _on_task_frames(self, msg: Any) -> None:
        try:
            actions = self.core.on_task_frames(decode_task_frames(msg), now_seconds(self))
        except ValueError as error:
            self.get_logger().error(f"{TASK_FRAMES}: {error}")
            return
        self._apply(actions)

    def _on_judge(self, msg: Any) -> None:
        try:
            verdict = decode_judge(msg)
        except ValueError as error:
            self.get_logger().error(f"{JUDGE}: {error}", throttle_duration_sec=1.0)
            return
        self._apply(self.core.on_judge(verdict, now_seconds(self)))

    def _on_stop_state(self, msg: Any) -> None:
        try:
            state = decode_stop_state(msg)
        except ValueError as error:
            self.get_logger().error(f"{STOP_STATE}: {error}", throttle_duration_sec=1.0)
            return
        self._apply(self.core.on_stop_state(state, now_seconds(self)))

    def _apply(self, actions: SupervisorActions) -> None:
        core = self.core
        if actions.tare:
            if self._tare_client.service_is_ready():
                self._tare_client.call_async(Trigger.Request())
                self.tare_requests += 1
            else:
                self.get_logger().warning(f"{TARE_SERVICE} is not available: the F/T is not tared")
        publishers = {TRIAL: self._trial, INSTRUCTION: self._instruction, SUBGOAL: self._subgoal}
        for topic, msg in supervisor_messages(actions, core):
            publishers[topic].publish(msg)
        if actions.subgoal is not None:
            self.get_logger().info(f"trial {core.trial}: sub-goal {actions.subgoal.index} "
                                   f"{actions.subgoal.subgoal.verb!r}")
        if actions.record is not None:
            record = actions.record
            self.get_logger().info(f"trial {record.trial} ({record.reason}): success={record.metrics.success} "
                                   f"sub-goals {record.metrics.subgoals_completed}/{len(core.spec.subgoals)}")

    def _cleanup(self) -> None:
        for subscription in self._inputs:
            self.destroy_subscription(subscription)
        for service in self._servers:
            self.destroy_service(service)
        self.destroy_client(self._reset_client)
        self.destroy_client(self._tare_client)
        for publisher in (self._instruction, self._subgoal, self._trial):
            self.destroy_lifecycle_publisher(publisher)
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``task_supervisor --ros-args --params-file params/task_supervisor.yaml``."""
    return run_node(SCHEMA, TaskSupervisorNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
