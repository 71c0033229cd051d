"""task_supervisor: the trial state machine, and the node with cell_sim on one executor (codecs: test_wire.py)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from std_srvs.srv import Trigger

from facet0_ros.control.hybrid_controller import ControlMode
from facet0_ros.cores.task_supervisor import TaskSupervisorCore
from facet0_ros.lockstep import spin_until_idle
from facet0_ros.nodes.cell_sim_node import CellSimNode
from facet0_ros.nodes.task_supervisor_node import TaskSupervisorConfig, TaskSupervisorNode
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.tasks import TASKS
from msg_schemas.params import ParameterError
from msg_schemas.wire import (
    STOP_FT_FAULT,
    JudgeVerdict,
    StopState,
    SubgoalCommand,
    SubgoalStats,
    TaskFrames,
    TrialEvent,
    TrialMetrics,
    decode_judge,
    decode_subgoal,
    decode_trial_record,
    encode_judge,
    encode_subgoal,
    encode_trial_event,
)

YAW = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) @ np.diag([1.0, -1.0, -1.0])


def frames(reset_id: int = 1, seed: int = 5) -> TaskFrames:
    return TaskFrames("ram", reset_id, seed, {"world": (np.zeros(3), np.eye(3)), "ram_slot": (np.ones(3), YAW)})


def verdict(index: int, complete: bool, reset_id: int = 1, peak: float = 3.0, success: bool = False) -> JudgeVerdict:
    return JudgeVerdict(reset_id, 1.0, index, complete, "approach", False, 0.0, 0.0, False,
                        SubgoalStats(0.5, peak, 1.0, False),
                        TrialMetrics(success, False, index + complete, peak, 1.0, 0.02, 9.0 if success else math.nan))


def started_core() -> TaskSupervisorCore:
    core = TaskSupervisorCore(TaskSupervisorConfig(task="ram", trial_timeout_s=10.0))
    assert core.request_start() is None
    core.reset_done(1, 0.0)
    actions = core.on_task_frames(frames(), 0.0)
    assert actions.trial_events == [("start", "")] and actions.subgoal.index == 0 and actions.tare
    return core


def test_a_trial_starts_only_once_the_cells_frames_of_that_reset_are_in():
    core = TaskSupervisorCore(TaskSupervisorConfig())
    core.request_start()
    assert core.on_task_frames(frames(reset_id=0), 0.0).subgoal is None  # the old reset's frames
    assert core.reset_done(1, 0.0).subgoal is None
    assert core.on_task_frames(frames(reset_id=1), 0.0).subgoal.index == 0
    assert core.state == "running" and core.seed == 5
    assert core.request_start() is not None  # one trial at a time


def test_advances_on_completion_tares_after_the_pick_and_ends_at_the_chain_end():
    core = started_core()
    assert core.on_judge(verdict(0, False), 0.1).subgoal is None
    actions = core.on_judge(verdict(0, True), 0.2)
    assert actions.subgoal.index == 1 and actions.tare  # the part's weight is tared out after the pick
    assert core.on_judge(verdict(0, True), 0.25).subgoal is None  # a repeated verdict advances nothing
    for i in range(1, 4):
        actions = core.on_judge(verdict(i, True), 0.3 + i)
        assert actions.subgoal.index == i + 1 and not actions.tare
    actions = core.on_judge(verdict(4, True, peak=60.0, success=True), 5.0)
    record = actions.record
    assert record.reason == "complete" and record.metrics.success and record.metrics.cycle_time_s == 9.0
    assert [s.verb for s in record.subgoals] == [g.verb for g in TASKS.get("ram").subgoals]
    assert all(s.completed for s in record.subgoals) and record.subgoals[4].stats.peak_force == 60.0
    assert [e for e, _ in actions.trial_events] == ["stop", "result"] and core.state == "idle"


def test_a_trial_times_out_and_one_can_be_aborted():
    core = started_core()
    core.on_judge(verdict(0, False, peak=2.0), 1.0)
    assert core.check_timeout(9.0).record is None
    record = core.check_timeout(10.5).record
    assert record.reason == "timeout" and not record.metrics.success
    assert not record.subgoals[0].completed and record.subgoals[0].stats.peak_force == 2.0
    core.request_start()
    core.reset_done(2, 11.0)
    core.on_task_frames(frames(reset_id=2), 11.0)
    assert core.abort(12.0).record.reason == "aborted" and core.abort(12.0) is None
    assert [r.trial for r in core.records] == [1, 2]


def test_an_ft_fault_stop_ends_the_trial_as_ft_fault_and_a_requested_stop_does_not():
    core = started_core()
    core.on_judge(verdict(3, False, peak=12.0), 4.0)
    assert core.on_stop_state(StopState(True, "requested on /safety/stop", 4.5, 1), 4.5).record is None
    assert core.on_stop_state(StopState(False, "reset on /safety/reset", 4.6, 1), 4.6).record is None
    assert core.state == "running"
    actions = core.on_stop_state(StopState(True, "ft_fault: /ft/wrench missing", 5.0, 2, STOP_FT_FAULT), 5.0)
    record = actions.record
    assert record.reason == "ft_fault" and not record.metrics.success and not record.metrics.violation
    assert [e for e, _ in actions.trial_events] == ["stop", "result"] and core.state == "idle"
    assert core.on_stop_state(StopState(True, "ft_fault", 5.1, 2, STOP_FT_FAULT), 5.1).record is None  # no trial


def test_verdicts_of_another_reset_are_ignored():
    core = started_core()
    assert core.on_judge(verdict(0, True, reset_id=0), 0.1).subgoal is None


def test_subgoal_message_round_trip_gives_the_controller_mode_of_the_subgoal():
    goal = TASKS.get("ram").subgoals[3]
    msg = to_msg(encode_subgoal(SubgoalCommand(2, 3, goal, YAW), "ram"))
    decoded = decode_subgoal(msg)
    assert decoded.subgoal == goal and decoded.index == 3 and decoded.trial == 2
    assert ControlMode.from_subgoal(decoded.subgoal, decoded.task_rotation).same_as(ControlMode.from_subgoal(goal, YAW))
    assert msg.name == "place" and msg.message == goal.instruction


def test_judge_and_trial_messages_round_trip():
    v = verdict(2, True, success=True)
    assert decode_judge(to_msg(encode_judge(v, "ram"))) == v
    core = started_core()
    core.on_judge(verdict(0, False), 1.0)
    record = core.abort(3.0).record
    assert repr(
        decode_trial_record(to_msg(encode_trial_event(TrialEvent("result", "ram", 1, 5, record=record))))
    ) == repr(record)


def test_rejects_an_unknown_task_naming_the_closest(ros):
    with pytest.raises(ParameterError, match="'task'"):
        TaskSupervisorNode(context=ros.context, parameter_overrides={"task": "rma"})
    with pytest.raises(ValueError, match="TaskSupervisorConfig.task = 'gpv' is not allowed.*did you mean 'gpu'"):
        TaskSupervisorConfig(task="gpv")


def test_start_trial_resets_the_cell_and_publishes_instruction_subgoal_and_start(ros):
    sim = ros.add(CellSimNode(context=ros.context, parameter_overrides={"mode": "lockstep", "base_seed": 11}))
    ros.add(TaskSupervisorNode(context=ros.context))
    trial, subgoal, instruction = (ros.collect(t) for t in ("/task/trial", "/task/subgoal", "/task/instruction"))
    client = topics.create_client(ros.probe, "/task_supervisor/start_trial")
    assert ros.spin_until(client.service_is_ready, 2.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(lambda: subgoal and trial and instruction, 3.0)
    assert future.result().success
    start = {kv.key: kv.value for kv in trial[0].values}
    assert trial[0].name == "start" and start["seed"] == "11" and start["task"] == "ram"
    command = decode_subgoal(subgoal[-1])
    assert command.index == 0 and command.subgoal.verb == "pick"
    assert instruction[-1].data == TASKS.get("ram").instruction
    assert sim.core.reset_id == 1
    refused = client.call_async(Trigger.Request())
    assert ros.spin_until(refused.done, 2.0) and not refused.result().success
    judges = ros.collect("/task/judge")
    for _ in range(20):
        sim.advance()
        spin_until_idle(ros.executor)
    assert judges and decode_judge(judges[-1]).reset_id == 1 and decode_judge(judges[-1]).subgoal_index == 0
