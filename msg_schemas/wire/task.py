"""The ``/task/*`` and ``/sim/task_frames`` payloads (diagnostic_msgs/DiagnosticStatus) and the reset reply.

Layouts in ``msg_schemas/topics.yaml``. Each payload is a typed dataclass with an ``encode_*``
returning :class:`~msg_schemas.wire.fields.StatusFields` and a ``decode_*`` reading any object with
DiagnosticStatus's fields (``name``, ``message``, ``values[i].key`` / ``.value``); a decode raises
ValueError naming the topic and the bad value.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from facet0_sim.tasks.spec import SubGoal
from msg_schemas.wire.fields import (
    StatusFields,
    parse_flag,
    parse_float,
    parse_floats,
    parse_int,
    require,
    status_fields,
    status_values,
)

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
TRIAL_END_REASONS = ("complete", "timeout", "aborted", "ft_fault")

Pose = tuple[np.ndarray, np.ndarray]  # (p (3,) m, R (3, 3)) in the base frame


# ----- /task/subgoal ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class SubgoalCommand:
    """The sub-goal in force as ``/task/subgoal`` carries it.

    The controller mode is ``ControlMode.from_subgoal(command.subgoal, command.task_rotation)``.

    Args:
        trial: the supervisor's trial number; index: position in the chain.
        subgoal: verb, instruction, force axes, setpoint (N, N·m, tool on environment), f_max N, task frame name.
        task_rotation: (3, 3) the task frame's orientation in the base frame for this trial.
    """

    trial: int
    index: int
    subgoal: SubGoal
    task_rotation: np.ndarray


def encode_subgoal(command: SubgoalCommand, task: str) -> StatusFields:
    """``/task/subgoal``: name = verb, message = instruction, hardware_id = task, values per the contract."""
    goal = command.subgoal
    return status_fields(goal.verb, goal.instruction, task, {
        "trial": command.trial, "index": command.index, "verb": goal.verb,
        "contact_critical": goal.contact_critical, "force_axes": ",".join(goal.force_axes),
        "force_setpoint": np.asarray(goal.force_setpoint, dtype=float), "f_max": float(goal.f_max),
        "task_frame": goal.task_frame, "task_frame_rotation": np.asarray(command.task_rotation, dtype=float),
    })


def decode_subgoal(msg: Any) -> SubgoalCommand:
    """Decode ``/task/subgoal``; ValueError naming the bad value."""
    values = status_values(msg)

    def get(key: str) -> str:
        return require(values, key, SUBGOAL)

    axes = get("force_axes")
    goal = SubGoal(verb=get("verb"), instruction=msg.message,
                   force_axes=tuple(a for a in axes.split(",") if a),
                   force_setpoint=tuple(parse_floats(get("force_setpoint"), 6, "force_setpoint")),
                   f_max=parse_float(get("f_max"), "f_max"), task_frame=get("task_frame"))
    rotation = parse_floats(get("task_frame_rotation"), 9, "task_frame_rotation").reshape(3, 3)
    return SubgoalCommand(trial=parse_int(get("trial"), "trial"), index=parse_int(get("index"), "index"),
                          subgoal=goal, task_rotation=rotation)


# ----- /sim/task_frames ------------------------------------------------------------------------------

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
    frames: Mapping[str, Pose]


def encode_task_frames(frames: TaskFrames) -> StatusFields:
    values: dict[str, Any] = {"task": frames.task, "reset_id": frames.reset_id, "seed": frames.seed}
    for name, (position, rotation) in frames.frames.items():
        values[f"frame.{name}"] = np.concatenate([np.asarray(position, dtype=float).reshape(3),
                                                  np.asarray(rotation, dtype=float).reshape(9)])
    return status_fields("task_frames", f"{len(frames.frames)} frames", frames.task, values)


def decode_task_frames(msg: Any) -> TaskFrames:
    values = status_values(msg)
    frames = {}
    for key, text in values.items():
        if key.startswith("frame."):
            pose = parse_floats(text, 12, key)
            frames[key.removeprefix("frame.")] = (pose[:3], pose[3:].reshape(3, 3))
    return TaskFrames(task=require(values, "task", TASK_FRAMES),
                      reset_id=parse_int(require(values, "reset_id", TASK_FRAMES), "reset_id"),
                      seed=parse_int(require(values, "seed", TASK_FRAMES), "seed"), frames=frames)


# ----- /task/judge -----------------------------------------------------------------------------------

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


def encode_judge(verdict: JudgeVerdict, task: str) -> StatusFields:
    s, t = verdict.subgoal, verdict.trial
    return status_fields("judge", verdict.phase, task, {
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


class _Reader:
    """Typed reads of one status's values, errors naming the topic and key."""

    def __init__(self, msg: Any, what: str) -> None:
        self.values, self.what = status_values(msg), what

    def text(self, key: str) -> str:
        return require(self.values, key, self.what)

    def int(self, key: str) -> int:
        return parse_int(self.text(key), key)

    def float(self, key: str) -> float:
        return parse_float(self.text(key), key)

    def flag(self, key: str) -> bool:
        return parse_flag(self.text(key), key)


def decode_judge(msg: Any) -> JudgeVerdict:
    r = _Reader(msg, JUDGE)
    return JudgeVerdict(
        reset_id=r.int("reset_id"), time_s=r.float("time_s"), subgoal_index=r.int("subgoal_index"),
        subgoal_complete=r.flag("subgoal_complete"), phase=r.text("phase"), contact=r.flag("contact"),
        wrench_norm=r.float("wrench_norm"), off_axis_force=r.float("off_axis_force"), violation=r.flag("violation"),
        subgoal=SubgoalStats(r.float("subgoal_duration_s"), r.float("subgoal_peak_force"),
                             r.float("subgoal_peak_off_axis_force"), r.flag("subgoal_violation")),
        trial=TrialMetrics(r.flag("success"), r.flag("trial_violation"), r.int("subgoals_completed"),
                           r.float("peak_force"), r.float("peak_off_axis_force"),
                           r.float("placement_error_mm"), r.float("cycle_time_s")),
    )


# ----- /task/trial -----------------------------------------------------------------------------------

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
        reason: "complete", "timeout", "aborted" or "ft_fault" (a protective stop on a lost F/T wrench).
        duration_s: node-clock time from start to stop.
    """

    task: str
    trial: int
    seed: int
    reason: str
    duration_s: float
    metrics: TrialMetrics
    subgoals: tuple[SubgoalResult, ...]


@dataclass(frozen=True)
class TrialEvent:
    """A ``/task/trial`` event: start, stop (with its reason) or result (with the record).

    Args:
        event: one of TRIAL_EVENTS.
        reason: why the trial stopped (empty on start).
        record: the finished trial (result events only).
    """

    event: str
    task: str
    trial: int
    seed: int
    reason: str = ""
    record: TrialRecord | None = None

    def __post_init__(self) -> None:
        if self.event not in TRIAL_EVENTS:
            raise ValueError(f"trial event {self.event!r} not one of {TRIAL_EVENTS}")
        if (self.record is not None) != (self.event == "result"):
            raise ValueError(f"trial event {self.event!r}: a record goes with (and only with) a result")


def encode_trial_event(event: TrialEvent) -> StatusFields:
    """``/task/trial``: name = start | stop | result; values task, trial, seed (+ reason; + metrics on result)."""
    values: dict[str, Any] = {"task": event.task, "trial": event.trial, "seed": event.seed}
    if event.reason:
        values["reason"] = event.reason
    record = event.record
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
    return status_fields(event.event, event.reason or event.event, event.task, values)


def decode_trial_record(msg: Any) -> TrialRecord:
    """Decode a ``/task/trial`` result event."""
    if msg.name != "result":
        raise ValueError(f"{TRIAL}: event {msg.name!r} is not a result")
    r = _Reader(msg, TRIAL)
    subgoals = []
    i = 0
    while f"subgoal.{i}.verb" in r.values:
        p = f"subgoal.{i}."
        subgoals.append(SubgoalResult(r.text(p + "verb"), r.flag(p + "completed"),
                                      SubgoalStats(r.float(p + "duration_s"), r.float(p + "peak_force"),
                                                   r.float(p + "peak_off_axis_force"), r.flag(p + "violation"))))
        i += 1
    metrics = TrialMetrics(r.flag("success"), r.flag("violation"), r.int("subgoals_completed"),
                           r.float("peak_force"), r.float("peak_off_axis_force"),
                           r.float("placement_error_mm"), r.float("cycle_time_s"))
    return TrialRecord(task=r.text("task"), trial=r.int("trial"), seed=r.int("seed"), reason=r.text("reason"),
                       duration_s=r.float("duration_s"), metrics=metrics, subgoals=tuple(subgoals))


def decode_trial_event(msg: Any) -> TrialEvent:
    """Decode any ``/task/trial`` event (a result with its record; its reason is the record's)."""
    if msg.name not in TRIAL_EVENTS:
        raise ValueError(f"{TRIAL}: event {msg.name!r} not one of {TRIAL_EVENTS}")
    r = _Reader(msg, TRIAL)
    record = decode_trial_record(msg) if msg.name == "result" else None
    reason = "" if msg.message == msg.name else msg.message  # the encoder's message: the reason, else the event
    return TrialEvent(msg.name, r.text("task"), r.int("trial"), r.int("seed"), reason, record)


# ----- /cell_sim/reset_trial response ----------------------------------------------------------------

@dataclass(frozen=True)
class ResetReply:
    """What ``/cell_sim/reset_trial`` (std_srvs/Trigger) answers in ``response.message``: the new reset
    counter and the reset's seed, as ``"reset_id=K seed=S"`` (the contract's layout)."""

    reset_id: int
    seed: int


_RESET_KEYS = ("reset_id", "seed")


def encode_reset_reply(reply: ResetReply) -> str:
    return f"reset_id={int(reply.reset_id)} seed={int(reply.seed)}"


def decode_reset_reply(text: str) -> ResetReply:
    """Decode a Trigger response message; ValueError naming the bad item."""
    values: dict[str, str] = {}
    for item in text.split():
        key, sep, value = item.partition("=")
        if not sep or key not in _RESET_KEYS or key in values:
            raise ValueError(f"{RESET_SERVICE} reply {text!r}: item {item!r}, expected reset_id=K seed=S")
        values[key] = value
    return ResetReply(reset_id=parse_int(require(values, "reset_id", RESET_SERVICE), "reset_id"),
                      seed=parse_int(require(values, "seed", RESET_SERVICE), "seed"))
