"""task_supervisor's core (no rclpy): the trial state machine, messages."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from std_msgs.msg import String

from facet0_ros.config.task_supervisor import TaskSupervisorConfig
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from facet0_sim.tasks.spec import TaskSpec
from msg_schemas.wire import (
    INSTRUCTION,
    STOP_FT_FAULT,
    SUBGOAL,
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
    encode_subgoal,
    encode_trial_event,
)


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
