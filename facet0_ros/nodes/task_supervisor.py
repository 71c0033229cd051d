"""task_supervisor: the trial lifecycle: reset, instruction, sub-goal chain, tare after a pick, timeout, results.

Core (:class:`TaskSupervisorCore`, no rclpy): the trial state machine. It starts a trial once the
cell has reset (its ``/sim/task_frames`` carry the new reset id), advances the sub-goal when the
judge reports the one in force complete, asks for a tare when a pick completes, and ends the trial
on chain completion, a timeout or an abort, with the judge's metrics as the result.
Node (:class:`TaskSupervisorNode`): services ``start_trial`` / ``abort_trial`` (std_srvs/Trigger),
publishes ``/task/instruction`` and ``/task/subgoal`` (latched) and ``/task/trial`` events, calls
``/cell_sim/reset_trial`` and ``/ft_driver/tare``.

This module also holds the codecs of the ``diagnostic_msgs/DiagnosticStatus`` payloads of the
``/task/*`` and ``/sim/task_frames`` topics (layouts in ``msg_schemas/topics.yaml``), which the
cell, the controller and the run command share.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from facet0_ros import topics
from facet0_ros.config.task_supervisor import TaskSupervisorConfig
from facet0_ros.control.hybrid_controller import ControlMode
from facet0_ros.diagnostics import now_seconds
from facet0_ros.lifecycle import DriverNode, run_node
from facet0_ros.params import schema_of
from facet0_sim.tasks import TASKS
from facet0_sim.tasks.spec import SubGoal, TaskSpec

NODE_NAME = "task_supervisor"
INSTRUCTION = "/task/instruction"
SUBGOAL = "/task/subgoal"
JUDGE = "/task/judge"
TRIAL = "/task/trial"
TASK_FRAMES = "/sim/task_frames"
START_SERVICE = "/task_supervisor/start_trial"
ABORT_SERVICE = "/task_supervisor/abort_trial"
RESET_SERVICE = "/cell_sim/reset_trial"
TARE_SERVICE = "/ft_driver/tare"
TRIAL_EVENTS = ("start", "stop", "result")



# ----- DiagnosticStatus payload codecs ---------------------------------------------------------------

SCHEMA = schema_of(NODE_NAME, TaskSupervisorConfig)


def status_values(msg: Any) -> dict[str, str]:
    """The key/value pairs of a ``diagnostic_msgs/DiagnosticStatus``."""
    return {kv.key: kv.value for kv in msg.values}


def _status(name: str, message: str, hardware_id: str, values: Mapping[str, Any]) -> Any:
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    return DiagnosticStatus(level=DiagnosticStatus.OK, name=name, message=message, hardware_id=hardware_id,
                            values=[KeyValue(key=k, value=_text(v)) for k, v in values.items()])


def _text(value: Any) -> str:
    """A value as the contract writes it: repr for floats (exact round trip), lowercase bools."""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, np.ndarray):
        return " ".join(repr(float(v)) for v in value.reshape(-1))
    return str(value)


def _floats(text: str, count: int, key: str) -> np.ndarray:
    values = np.array([float(v) for v in text.replace(",", " ").split()], dtype=np.float64)
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise ValueError(f"{key}: {text!r}, expected {count} finite numbers")
    return values


def _flag(text: str, key: str) -> bool:
    if text not in ("true", "false"):
        raise ValueError(f"{key}: {text!r}, expected true or false")
    return text == "true"


def _field(values: Mapping[str, str], key: str, what: str) -> str:
    if key not in values:
        raise ValueError(f"{what}: missing value {key!r} (has {sorted(values)})")
    return values[key]


@dataclass(frozen=True)
class SubgoalCommand:
    """The sub-goal in force as ``/task/subgoal`` carries it.

    Args:
        trial: the supervisor's trial number; index: position in the chain.
        subgoal: verb, instruction, force axes, setpoint (N, N·m, tool on environment), f_max N, task frame name.
        task_rotation: (3, 3) the task frame's orientation in the base frame for this trial.
    """

    trial: int
    index: int
    subgoal: SubGoal
    task_rotation: np.ndarray

    def mode(self) -> ControlMode:
        """The controller mode of this sub-goal (``ControlMode.from_subgoal`` with the trial's task frame)."""
        return ControlMode.from_subgoal(self.subgoal, self.task_rotation)


def subgoal_to_msg(command: SubgoalCommand, task: str) -> Any:
    """``/task/subgoal``: name = verb, message = instruction, hardware_id = task, values per the contract."""
    goal = command.subgoal
    return _status(goal.verb, goal.instruction, task, {
        "trial": command.trial, "index": command.index, "verb": goal.verb,
        "contact_critical": goal.contact_critical, "force_axes": ",".join(goal.force_axes),
        "force_setpoint": np.asarray(goal.force_setpoint, dtype=float), "f_max": float(goal.f_max),
        "task_frame": goal.task_frame, "task_frame_rotation": np.asarray(command.task_rotation, dtype=float),
    })


def msg_to_subgoal(msg: Any) -> SubgoalCommand:
    """Decode ``/task/subgoal``; ValueError naming the bad value."""
    values = status_values(msg)
    what = SUBGOAL
    axes = _field(values, "force_axes", what)
    goal = SubGoal(verb=_field(values, "verb", what), instruction=msg.message,
                   force_axes=tuple(a for a in axes.split(",") if a),
                   force_setpoint=tuple(_floats(_field(values, "force_setpoint", what), 6, "force_setpoint")),
                   f_max=float(_field(values, "f_max", what)), task_frame=_field(values, "task_frame", what))
    rotation = _floats(_field(values, "task_frame_rotation", what), 9, "task_frame_rotation").reshape(3, 3)
    return SubgoalCommand(trial=int(_field(values, "trial", what)), index=int(_field(values, "index", what)),
                          subgoal=goal, task_rotation=rotation)


@dataclass(frozen=True)
class TaskFrames:
    """``/sim/task_frames``: the cell's task frames for one reset (static for the trial).

    Args:
        task: the cell's task; reset_id: the cell's reset counter; seed: the reset's seed.
        frames: frame name -> (p (3,) m, R (3, 3)) in the base frame.
    """

    task: str
    reset_id: int
    seed: int
    frames: Mapping[str, tuple[np.ndarray, np.ndarray]]


def task_frames_to_msg(frames: TaskFrames) -> Any:
    values: dict[str, Any] = {"task": frames.task, "reset_id": frames.reset_id, "seed": frames.seed}
    for name, (position, rotation) in frames.frames.items():
        values[f"frame.{name}"] = np.concatenate([position, np.asarray(rotation).reshape(9)])
    return _status("task_frames", f"{len(frames.frames)} frames", frames.task, values)


def msg_to_task_frames(msg: Any) -> TaskFrames:
    values = status_values(msg)
    frames = {}
    for key, text in values.items():
        if key.startswith("frame."):
            pose = _floats(text, 12, key)
            frames[key.removeprefix("frame.")] = (pose[:3], pose[3:].reshape(3, 3))
    return TaskFrames(task=_field(values, "task", TASK_FRAMES), reset_id=int(_field(values, "reset_id", TASK_FRAMES)),
                      seed=int(_field(values, "seed", TASK_FRAMES)), frames=frames)


@dataclass(frozen=True)
class SubgoalStats:
    """One sub-goal's figures so far: s since it came in force, peak contact and off-axis force N, violation."""

    duration_s: float
    peak_force: float
    peak_off_axis_force: float
    violation: bool


@dataclass(frozen=True)
class TrialMetrics:
    """The judge's trial metrics so far (``facet0_sim.judge.TrialResult``)."""

    success: bool
    violation: bool
    subgoals_completed: int
    peak_force: float
    peak_off_axis_force: float
    placement_error_mm: float
    cycle_time_s: float


@dataclass(frozen=True)
class JudgeVerdict:
    """``/task/judge``: one control step's verdict, the sub-goal's figures and the trial's metrics.

    Args:
        reset_id: the cell's reset counter (which trial the verdict belongs to).
        time_s: sim time since the reset.
        subgoal_index, subgoal_complete, phase, contact, wrench_norm (N), off_axis_force (N): the contract's six.
        violation: this step is above the sub-goal's f_max.
        subgoal: the figures of the sub-goal in force; trial: the metrics so far.
    """

    reset_id: int
    time_s: float
    subgoal_index: int
    subgoal_complete: bool
    phase: str
    contact: bool
    wrench_norm: float
    off_axis_force: float
    violation: bool
    subgoal: SubgoalStats
    trial: TrialMetrics


def judge_to_msg(verdict: JudgeVerdict, task: str) -> Any:
    s, t = verdict.subgoal, verdict.trial
    return _status("judge", verdict.phase, task, {
        "subgoal_index": verdict.subgoal_index, "subgoal_complete": verdict.subgoal_complete,
        "phase": verdict.phase, "contact": verdict.contact, "wrench_norm": verdict.wrench_norm,
        "off_axis_force": verdict.off_axis_force, "violation": verdict.violation,
        "reset_id": verdict.reset_id, "time_s": verdict.time_s,
        "subgoal_duration_s": s.duration_s, "subgoal_peak_force": s.peak_force,
        "subgoal_peak_off_axis_force": s.peak_off_axis_force, "subgoal_violation": s.violation,
        "success": t.success, "trial_violation": t.violation, "subgoals_completed": t.subgoals_completed,
        "peak_force": t.peak_force, "peak_off_axis_force": t.peak_off_axis_force,
        "placement_error_mm": t.placement_error_mm, "cycle_time_s": t.cycle_time_s,
    })


def msg_to_judge(msg: Any) -> JudgeVerdict:
    v = status_values(msg)

    def get(key: str) -> str:
        return _field(v, key, JUDGE)

    return JudgeVerdict(
        reset_id=int(get("reset_id")), time_s=float(get("time_s")), subgoal_index=int(get("subgoal_index")),
        subgoal_complete=_flag(get("subgoal_complete"), "subgoal_complete"), phase=get("phase"),
        contact=_flag(get("contact"), "contact"), wrench_norm=float(get("wrench_norm")),
        off_axis_force=float(get("off_axis_force")), violation=_flag(get("violation"), "violation"),
        subgoal=SubgoalStats(float(get("subgoal_duration_s")), float(get("subgoal_peak_force")),
                             float(get("subgoal_peak_off_axis_force")), _flag(get("subgoal_violation"), "subgoal_violation")),
        trial=TrialMetrics(_flag(get("success"), "success"), _flag(get("trial_violation"), "trial_violation"),
                           int(get("subgoals_completed")), float(get("peak_force")), float(get("peak_off_axis_force")),
                           float(get("placement_error_mm")), float(get("cycle_time_s"))),
    )


@dataclass(frozen=True)
class SubgoalResult:
    """One sub-goal of a finished trial."""

    verb: str
    completed: bool
    stats: SubgoalStats


@dataclass(frozen=True)
class TrialRecord:
    """One finished trial: who, why it ended, the judge's metrics and the per-sub-goal figures.

    Args:
        reason: "complete", "timeout" or "aborted".
        duration_s: node-clock time from start to stop.
    """

    task: str
    trial: int
    seed: int
    reason: str
    duration_s: float
    metrics: TrialMetrics
    subgoals: tuple[SubgoalResult, ...]


def trial_event_to_msg(event: str, task: str, trial: int, seed: int, record: TrialRecord | None = None,
                       reason: str = "") -> Any:
    """``/task/trial``: name = start | stop | result; values task, trial, seed (+ metrics on result)."""
    if event not in TRIAL_EVENTS:
        raise ValueError(f"trial event {event!r} not one of {TRIAL_EVENTS}")
    values: dict[str, Any] = {"task": task, "trial": trial, "seed": seed}
    if reason:
        values["reason"] = reason
    if record is not None:
        m = record.metrics
        values.update({"success": m.success, "violation": m.violation, "peak_off_axis_force": m.peak_off_axis_force,
                       "placement_error_mm": m.placement_error_mm, "cycle_time_s": m.cycle_time_s,
                       "subgoals_completed": m.subgoals_completed, "peak_force": m.peak_force,
                       "duration_s": record.duration_s, "reason": record.reason})
        for i, sub in enumerate(record.subgoals):
            values.update({f"subgoal.{i}.verb": sub.verb, f"subgoal.{i}.completed": sub.completed,
                           f"subgoal.{i}.duration_s": sub.stats.duration_s,
                           f"subgoal.{i}.peak_force": sub.stats.peak_force,
                           f"subgoal.{i}.peak_off_axis_force": sub.stats.peak_off_axis_force,
                           f"subgoal.{i}.violation": sub.stats.violation})
    return _status(event, reason or event, task, values)


def msg_to_trial_record(msg: Any) -> TrialRecord:
    """Decode a ``/task/trial`` result event."""
    v = status_values(msg)
    if msg.name != "result":
        raise ValueError(f"{TRIAL}: event {msg.name!r} is not a result")

    def get(key: str) -> str:
        return _field(v, key, TRIAL)

    subgoals = []
    i = 0
    while f"subgoal.{i}.verb" in v:
        p = f"subgoal.{i}."
        subgoals.append(SubgoalResult(get(p + "verb"), _flag(get(p + "completed"), p + "completed"),
                                      SubgoalStats(float(get(p + "duration_s")), float(get(p + "peak_force")),
                                                   float(get(p + "peak_off_axis_force")),
                                                   _flag(get(p + "violation"), p + "violation"))))
        i += 1
    metrics = TrialMetrics(_flag(get("success"), "success"), _flag(get("violation"), "violation"),
                           int(get("subgoals_completed")), float(get("peak_force")), float(get("peak_off_axis_force")),
                           float(get("placement_error_mm")), float(get("cycle_time_s")))
    return TrialRecord(task=get("task"), trial=int(get("trial")), seed=int(get("seed")), reason=get("reason"),
                       duration_s=float(get("duration_s")), metrics=metrics, subgoals=tuple(subgoals))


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
                               topics.create_subscription(self, TASK_FRAMES, self._on_task_frames)]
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
        from std_srvs.srv import Trigger

        self._reset_client.call_async(Trigger.Request()).add_done_callback(self._on_reset_response)
        response.success, response.message = True, f"trial {self.core.trial} starting"
        return response

    def _on_reset_response(self, future: Any) -> None:
        result = future.result()
        if result is None or not result.success:
            self.get_logger().error(f"{RESET_SERVICE} failed: {getattr(result, 'message', 'no response')}")
            self.core.reset_failed()
            return
        reset_id = int(dict(item.split("=") for item in result.message.split())["reset_id"])
        self._apply(self.core.reset_done(reset_id, now_seconds(self)))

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
            actions = self.core.on_task_frames(msg_to_task_frames(msg), now_seconds(self))
        except ValueError as error:
            self.get_logger().error(f"{TASK_FRAMES}: {error}")
            return
        self._apply(actions)

    def _on_judge(self, msg: Any) -> None:
        try:
            verdict = msg_to_judge(msg)
        except ValueError as error:
            self.get_logger().error(f"{JUDGE}: {error}", throttle_duration_sec=1.0)
            return
        self._apply(self.core.on_judge(verdict, now_seconds(self)))

    def _apply(self, actions: SupervisorActions) -> None:
        from std_msgs.msg import String
        from std_srvs.srv import Trigger

        core, task = self.core, self.core.spec.name
        if actions.tare:
            if self._tare_client.service_is_ready():
                self._tare_client.call_async(Trigger.Request())
                self.tare_requests += 1
            else:
                self.get_logger().warning(f"{TARE_SERVICE} is not available: the F/T is not tared")
        for event, reason in actions.trial_events:
            if event != "result":
                self._trial.publish(trial_event_to_msg(event, task, core.trial, core.seed, reason=reason))
        if actions.instruction is not None:
            self._instruction.publish(String(data=actions.instruction))
        if actions.subgoal is not None:
            self._subgoal.publish(subgoal_to_msg(actions.subgoal, task))
            self.get_logger().info(f"trial {core.trial}: sub-goal {actions.subgoal.index} "
                                   f"{actions.subgoal.subgoal.verb!r}")
        if actions.record is not None:
            record = actions.record
            self._trial.publish(trial_event_to_msg("result", task, record.trial, record.seed, record))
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
    import sys

    sys.exit(main())
