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

import math
import sys
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from std_msgs.msg import String
from std_srvs.srv import Trigger

from facet0_ros.config.task_supervisor import TaskSupervisorConfig
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode, run_node
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from facet0_sim.tasks.spec import TaskSpec
from msg_schemas.params import schema_of
from msg_schemas.wire import (
    ABORT_SERVICE,
    INSTRUCTION,
    JUDGE,
    RESET_SERVICE,
    START_SERVICE,
    STOP_FT_FAULT,
    STOP_STATE,
    SUBGOAL,
    TARE_SERVICE,
    TASK_FRAMES,
    TRIAL,
    JudgeVerdict,
    StopState,
    SubgoalCommand,
    SubgoalResult,
    SubgoalStats,
    TaskFrames,
    TrialEvent,
    TrialMetrics,
    TrialRecord,
    decode_judge,
    decode_reset_reply,
    decode_stop_state,
    decode_task_frames,
    encode_subgoal,
    encode_trial_event,
)

NODE_NAME = "task_supervisor"



SCHEMA = schema_of(NODE_NAME, TaskSupervisorConfig)


# ----- core ------------------------------------------------------------------------------------------

@dataclass
class SupervisorActions:
    """What the node must do after a core call, in this order."""

    trial_events: list[tuple[str, str]] = field(default_factory=list)  # (event, reason)
    subgoal: SubgoalCommand | None = None
    instruction: str | None = None
    tare: bool = False
    record: TrialRecord | None = None


_IDLE, _RESETTING, _RUNNING = "idle", "resetting", "running"


class TaskSupervisorCore:
    """The trial state machine, without ROS: idle -> resetting -> running -> idle.

    Args:
        config: the settings.
        spec: the task (default: ``TASKS.get(config.task)``).
    """

    def __init__(self, config: TaskSupervisorConfig, spec: TaskSpec | None = None) -> None:
        self.config = config
        self.spec = spec or TASKS.get(config.task)
        self.records: list[TrialRecord] = []
        self.trial = 0
        self._state = _IDLE
        self._expected_reset = -1
        self._frames: TaskFrames | None = None
        self._index = 0
        self._start_s = math.nan
        self._seed = -1
        self._done: list[SubgoalResult] = []
        self._last: JudgeVerdict | None = None

    @property
    def state(self) -> str:
        return self._state

    @property
    def subgoal_index(self) -> int:
        return self._index

    @property
    def seed(self) -> int:
        """The seed of the trial under way (or the last one), -1 before the first."""
        return self._seed

    def request_start(self) -> str | None:
        """Begin a trial (the node then resets the cell); an error message if one is under way."""
        if self._state != _IDLE:
            return f"trial {self.trial} is {self._state}; abort it first"
        self.trial += 1
        self._state = _RESETTING
        self._expected_reset = -1
        return None

    def reset_failed(self) -> None:
        """The cell could not reset: back to idle."""
        self._state = _IDLE

    def reset_done(self, reset_id: int, now_s: float) -> SupervisorActions:
        """The cell reset with ``reset_id``; the trial starts once its task frames are in."""
        self._expected_reset = reset_id
        return self._maybe_begin(now_s)

    def on_task_frames(self, frames: TaskFrames, now_s: float) -> SupervisorActions:
        if frames.task != self.spec.name:
            raise ValueError(f"the cell runs task {frames.task!r}, the supervisor {self.spec.name!r}")
        self._frames = frames
        return self._maybe_begin(now_s)

    def _maybe_begin(self, now_s: float) -> SupervisorActions:
        frames = self._frames
        if self._state != _RESETTING or frames is None or frames.reset_id != self._expected_reset:
            return SupervisorActions()
        self._state, self._index, self._start_s, self._seed = _RUNNING, 0, now_s, frames.seed
        self._done, self._last = [], None
        return SupervisorActions(trial_events=[("start", "")], instruction=self.spec.instruction,
                                 subgoal=self._command(0), tare=self.config.tare_at_start)

    def _command(self, index: int) -> SubgoalCommand:
        goal = self.spec.subgoals[index]
        rotation = self._frames.frames[goal.task_frame][1] if goal.task_frame != "world" else np.eye(3)
        return SubgoalCommand(trial=self.trial, index=index, subgoal=goal, task_rotation=rotation)

    def on_judge(self, verdict: JudgeVerdict, now_s: float) -> SupervisorActions:
        """A verdict: advance on completion of the sub-goal in force; finish at the chain's end."""
        if self._state != _RUNNING or verdict.reset_id != self._expected_reset:
            return SupervisorActions()
        self._last = verdict
        if verdict.subgoal_index != self._index or not verdict.subgoal_complete:
            return SupervisorActions()
        goal = self.spec.subgoals[self._index]
        self._done.append(SubgoalResult(goal.verb, True, verdict.subgoal))
        tare = goal.verb == "pick" and self.config.tare_after_pick
        self._index += 1
        if self._index == len(self.spec.subgoals):
            actions = self._finish("complete", now_s)
            actions.tare = tare
            return actions
        return SupervisorActions(subgoal=self._command(self._index), tare=tare)

    def on_stop_state(self, state: StopState, now_s: float) -> SupervisorActions:
        """A protective stop raised on a lost F/T wrench ends the trial under way as failed (reason ``ft_fault``);
        any other stop leaves it running (held, it times out unless reset)."""
        if self._state == _RUNNING and state.stopped and state.cause == STOP_FT_FAULT:
            return self._finish(STOP_FT_FAULT, now_s)
        return SupervisorActions()

    def check_timeout(self, now_s: float) -> SupervisorActions:
        if self._state == _RUNNING and now_s - self._start_s > self.config.trial_timeout_s:
            return self._finish("timeout", now_s)
        return SupervisorActions()

    def abort(self, now_s: float) -> SupervisorActions | None:
        """End the trial under way as aborted (None if there is none)."""
        if self._state == _RESETTING:
            self._state = _IDLE
            return SupervisorActions(trial_events=[("stop", "aborted")])
        if self._state != _RUNNING:
            return None
        return self._finish("aborted", now_s)

    def _finish(self, reason: str, now_s: float) -> SupervisorActions:
        self._state = _IDLE
        record = TrialRecord(task=self.spec.name, trial=self.trial, seed=self._seed, reason=reason,
                             duration_s=now_s - self._start_s, metrics=self._metrics(), subgoals=self._subgoals())
        self.records.append(record)
        return SupervisorActions(trial_events=[("stop", reason), ("result", reason)], record=record)

    def _metrics(self) -> TrialMetrics:
        if self._last is None:
            return TrialMetrics(False, False, 0, 0.0, 0.0, math.nan, math.nan)
        return self._last.trial

    def _subgoals(self) -> tuple[SubgoalResult, ...]:
        results = list(self._done)
        for i in range(len(results), len(self.spec.subgoals)):
            in_force = i == self._index and self._last is not None and self._last.subgoal_index == i
            stats = self._last.subgoal if in_force else SubgoalStats(0.0, 0.0, 0.0, False)
            results.append(SubgoalResult(self.spec.subgoals[i].verb, False, stats))
        return tuple(results)


# ----- node ------------------------------------------------------------------------------------------

def supervisor_messages(actions: SupervisorActions, core: TaskSupervisorCore) -> list[tuple[str, Any]]:
    """The (topic, message) pairs the supervisor publishes for ``actions``, in order (the tare is the caller's)."""
    task, messages = core.spec.name, []
    for event, reason in actions.trial_events:
        if event != "result":
            messages.append((TRIAL, to_msg(encode_trial_event(TrialEvent(event, task, core.trial, core.seed, reason)))))
    if actions.instruction is not None:
        messages.append((INSTRUCTION, String(data=actions.instruction)))
    if actions.subgoal is not None:
        messages.append((SUBGOAL, to_msg(encode_subgoal(actions.subgoal, task))))
    if actions.record is not None:
        record = actions.record
        messages.append((TRIAL, to_msg(encode_trial_event(TrialEvent("result", task, record.trial, record.seed,
                                                                     record=record)))))
    return messages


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
