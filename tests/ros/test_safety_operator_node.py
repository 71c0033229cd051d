"""safety_operator: row due now, one S_task step per decision, malformed chunks rejected, params from the cell."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import JointState

from facet0_ros.cores.safety_operator import ChunkExecutor, measured_state
from facet0_ros.nodes.safety_operator_node import SafetyOperatorNode, SafetyOperatorNodeConfig
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.safety.safety_operator import SafetyConfig, SafetyOperator
from facet0_sim.tasks import TASKS
from msg_schemas.params import ParameterError
from msg_schemas.wire import (
    STOP_FT_FAULT,
    SubgoalCommand,
    decode_stop_state,
    decode_target,
    encode_chunk,
    encode_subgoal,
)

ROW = 1.0 / 15.0
TCP = np.array([0.5, 0.0, 0.3])
DOWN = np.diag([1.0, -1.0, -1.0])  # TCP z pointing down


def chunk_towards(points: np.ndarray) -> np.ndarray:
    chunk = np.zeros((50, 13))
    chunk[:, :3] = points
    chunk[:, 3:6] = pin.log3(DOWN)
    chunk[:, 6] = 1.0
    return chunk


def test_row_due_follows_the_chunk_stamp_and_expires_past_the_horizon():
    executor = ChunkExecutor(SafetyOperator(SafetyConfig()), ROW, 7, 0.05)
    assert executor.row_due(0.0) is None
    executor.set_chunk(chunk_towards(np.tile(TCP, (50, 1))), stamp_s=10.0)
    assert [executor.row_due(t) for t in (9.9, 10.0, 10.07, 10.2, 10.0 + 49 * ROW)] == [0, 0, 1, 3, 49]
    assert executor.row_due(10.0 + 50 * ROW) is None


def test_steps_the_core_on_the_row_due_with_the_first_seven_columns():
    rows = TCP + np.outer(np.arange(50), [0.002, 0.0, 0.0])
    chunk = chunk_towards(rows)
    chunk[:, 7:] = 99.0  # predicted wrench: never executed
    executor = ChunkExecutor(SafetyOperator(SafetyConfig()), ROW, 7, 0.05)
    reference = SafetyOperator(SafetyConfig())
    state = np.concatenate([TCP, pin.log3(DOWN), [1.0]])
    executor.set_chunk(chunk, stamp_s=0.0)
    out = executor.step(0.14, state, contact_critical=False)  # row 2
    np.testing.assert_array_equal(out.target, reference.step(chunk[2, :7], state).target)


def test_the_largest_target_jump_at_a_chunk_switch_is_measured_and_a_stale_chunk_replays_no_old_row():
    rows = TCP + np.outer(np.arange(50), [0.001, 0.0, 0.0])  # 1 mm per row along x
    executor = ChunkExecutor(SafetyOperator(SafetyConfig()), ROW, 7, 0.05)
    state = np.concatenate([TCP, pin.log3(DOWN), [1.0]])
    executor.set_chunk(chunk_towards(rows), stamp_s=0.0)
    executor.step(0.10, state, contact_critical=False)  # row 1
    # a chunk computed from an observation at 0.0 arrives at 0.2 (inference latency): row 3 is due, not row 0
    executor.set_chunk(chunk_towards(rows), stamp_s=0.0)
    executor.step(0.20, state, contact_critical=False)
    assert executor.row_due(0.20) == 3 and executor.max_switch_jump_m == pytest.approx(0.002)
    executor.set_chunk(chunk_towards(rows + [0.0, 0.005, 0.0]), stamp_s=0.2 - 3 * ROW)  # a new plan 5 mm aside
    executor.step(0.20, state, contact_critical=False)
    assert executor.max_switch_jump_m == pytest.approx(0.005)
    executor.reset()
    executor.set_chunk(chunk_towards(rows), stamp_s=1.0)
    executor.step(1.0, state, contact_critical=False)  # the first chunk of a trial is no switch
    assert executor.max_switch_jump_m == pytest.approx(0.005)


def test_measured_state_is_the_tcp_pose_as_a_rotation_vector_and_the_opening():
    q = pin.Quaternion(DOWN)
    state = measured_state(TCP, [q.x, q.y, q.z, q.w], 0.04)
    np.testing.assert_allclose(pin.exp3(state[3:6]), DOWN, atol=1e-12)
    assert state[6] == pytest.approx(0.5)


def test_inconsistent_boxes_are_refused_naming_the_field(ros):
    with pytest.raises(ValueError, match="workspace_max"):
        SafetyOperatorNodeConfig(workspace_min=(0.5, 0.0, 0.0), workspace_max=(0.4, 1.0, 1.0))
    with pytest.raises(ParameterError, match="max_step_translation"):
        SafetyOperatorNode(context=ros.context, parameter_overrides={"max_step_translation": 0.5})


@pytest.fixture
def node(ros):
    operator = ros.add(SafetyOperatorNode(context=ros.context, parameter_overrides={"max_step_translation": 0.005}))
    return operator


def publish_state(ros) -> None:
    pose = PoseStamped()
    pose.header.frame_id = "base_link"
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = TCP.tolist()
    q = pin.Quaternion(DOWN)
    pose.pose.orientation.x, pose.pose.orientation.y, pose.pose.orientation.z, pose.pose.orientation.w = (
        q.x,
        q.y,
        q.z,
        q.w,
    )
    ros.publish("/arm/ee_pose", pose)
    ros.publish("/gripper/state", JointState(name=["gripper_width"], position=[0.08], velocity=[0.0], effort=[0.0]))


def test_node_publishes_the_rate_limited_target_and_an_event_per_intervention(ros, node):
    targets, events = ros.collect("/safety/target"), ros.collect("/safety/events")
    for topic in ("/arm/ee_pose", "/gripper/state", "/policy/refined_chunk"):
        assert ros.wait_for_subscribers(topic)
    publish_state(ros)
    ros.spin_for(0.05)
    stamp = node.get_clock().now().to_msg()
    ros.publish(
        "/policy/refined_chunk", to_msg(encode_chunk(chunk_towards(np.tile(TCP + [0.05, 0.0, 0.0], (50, 1)))), stamp)
    )
    assert ros.spin_until(lambda: targets and events, 2.0)
    target = decode_target(targets[0])
    assert target[0] == pytest.approx(TCP[0] + 0.005)  # one decision moves at most max_step_translation
    assert targets[0].header.stamp == stamp  # the observation time travels on
    assert events[0].status[0].name == "translation_limit"
    for _ in range(40):  # fresh state keeps coming: the held chunk is stepped again each decision
        publish_state(ros)
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: len(targets) >= 3, 2.0)
    assert decode_target(targets[2])[0] == pytest.approx(TCP[0] + 0.015)


def test_a_nan_chunk_is_rejected_and_the_previous_target_holds(ros, node):
    targets, events = ros.collect("/safety/target"), ros.collect("/safety/events")
    for topic in ("/arm/ee_pose", "/gripper/state", "/policy/refined_chunk"):
        assert ros.wait_for_subscribers(topic)
    publish_state(ros)
    ros.spin_for(0.05)
    msg = to_msg(encode_chunk(chunk_towards(np.tile(TCP, (50, 1)))), node.get_clock().now().to_msg())
    msg.points[0].positions = [math.nan] + list(msg.points[0].positions[1:])
    ros.publish("/policy/refined_chunk", msg)
    assert ros.spin_until(lambda: events, 2.0)
    assert events[0].status[0].name == "rejected_chunk" and "non-finite" in events[0].status[0].message
    ros.spin_for(0.15)
    assert targets == [] and node.rejected_chunks == 1


def test_a_fresh_chunk_is_stepped_once_and_a_stalled_one_at_the_decision_period() -> None:
    executor = ChunkExecutor(SafetyOperator(SafetyConfig()), 1.0 / 15.0, 7, 0.05)
    state = np.array([0.5, 0.0, 0.3, np.pi, 0.0, 0.0, 1.0])
    chunk = np.tile(np.concatenate([state, np.zeros(6)]), (50, 1))
    executor.set_chunk(chunk, 0.0)
    assert executor.step(0.0, state, False) is not None  # on arrival
    assert not executor.due(0.05)  # a timer tick with the next chunk about to arrive: no double step
    assert executor.due(0.075)  # the stream stalled: step the held chunk ...
    executor.step(0.075, state, False)
    assert not executor.due(0.1) and executor.due(0.125)  # ... then at the decision period


def test_a_stopped_executor_withholds_every_chunk_and_a_release_forgets_the_reference() -> None:
    executor = ChunkExecutor(SafetyOperator(SafetyConfig()), ROW, 7, 0.05)
    state = np.concatenate([TCP, pin.log3(DOWN), [1.0]])
    far = chunk_towards(np.tile(TCP + [0.05, 0.0, 0.0], (50, 1)))
    assert executor.set_chunk(far, 0.0) and executor.step(0.0, state, False) is not None
    executor.stop()
    assert not executor.set_chunk(far, 0.05) and executor.withheld_chunks == 1
    assert executor.due(0.2) and executor.step(0.2, state, False) is None  # the timer issues nothing either
    executor.release()
    held = state.copy()
    held[0] += 0.003  # where the arm came to rest
    assert executor.set_chunk(far, 0.3)
    out = executor.step(0.3, held, False)
    assert out.target[0] == pytest.approx(held[0] + 0.01)  # one step from the measured state, not the old target


def _call(ros, client) -> object:
    future = client.call_async(client.srv_type.Request())
    assert ros.spin_until(future.done, 5.0)
    return future.result()


def test_stop_and_reset_services_latch_the_state_withhold_chunks_and_resume_on_the_next_chunk(ros, node):
    targets, events = ros.collect("/safety/target"), ros.collect("/safety/events")
    states = ros.collect("/safety/stop_state")
    stop, reset = topics.create_client(ros.probe, "/safety/stop"), topics.create_client(ros.probe, "/safety/reset")
    for topic in ("/arm/ee_pose", "/gripper/state", "/policy/refined_chunk"):
        assert ros.wait_for_subscribers(topic)
    assert ros.spin_until(lambda: stop.service_is_ready() and reset.service_is_ready() and states, 5.0)
    assert not decode_stop_state(states[0]).stopped and states[0].message == "configured"  # latched at configure

    def chunk() -> None:
        publish_state(ros)
        ros.spin_for(0.02)
        stamp = node.get_clock().now().to_msg()
        far = chunk_towards(np.tile(TCP + [0.05, 0.0, 0.0], (50, 1)))
        ros.publish("/policy/refined_chunk", to_msg(encode_chunk(far), stamp))

    chunk()
    assert ros.spin_until(lambda: targets, 2.0)
    reply = _call(ros, stop)
    assert reply.success and reply.message == "stopped (stop 1)"
    assert ros.spin_until(lambda: len(states) == 2, 2.0)
    state = decode_stop_state(states[1])
    assert state.stopped and state.stops == 1 and states[1].level == b"\x02"
    assert _call(ros, stop).message == "already stopped (stop 1)"
    issued = len(targets)
    events.clear()
    for _ in range(3):
        chunk()
    ros.spin_for(0.2)  # the decision timer runs too
    assert len(targets) == issued  # nothing new reaches the controller
    withheld = [s for e in events for s in e.status if s.name == "protective_stop"]
    assert [s.message for s in withheld] == ["chunk"] * 3 and node.core.withheld_chunks == 3
    assert _call(ros, reset).message == "released"
    assert ros.spin_until(lambda: len(states) == 3, 2.0) and not decode_stop_state(states[2]).stopped
    assert _call(ros, reset).message == "not stopped"
    chunk()
    assert ros.spin_until(lambda: len(targets) > issued, 2.0)
    assert decode_target(targets[-1])[0] == pytest.approx(TCP[0] + 0.005)  # from the measured state
    late = []
    topics.create_subscription(ros.probe, "/safety/stop_state", late.append)
    assert ros.spin_until(lambda: late, 5.0) and late[0].message == "reset on /safety/reset"


def test_a_wrench_missing_past_ft_loss_stop_s_in_a_contact_critical_subgoal_stops_and_reset_waits_for_it(ros, node):
    states, events = ros.collect("/safety/stop_state"), ros.collect("/safety/events")
    reset = topics.create_client(ros.probe, "/safety/reset")
    for topic in ("/arm/ee_pose", "/ft/wrench", "/task/subgoal"):
        assert ros.wait_for_subscribers(topic)
    assert ros.spin_until(lambda: reset.service_is_ready() and states, 5.0)
    sample = WrenchStamped()
    sample.header.frame_id = "ft_sensor"

    def stream(seconds: float, wrench: bool) -> None:
        for _ in range(round(seconds / 0.01)):
            if wrench:
                ros.publish("/ft/wrench", sample)
            publish_state(ros)
            ros.spin_for(0.01)

    stream(0.1, wrench=True)
    place = TASKS.get("ram").subgoals[3]
    ros.publish("/task/subgoal", to_msg(encode_subgoal(SubgoalCommand(1, 3, place, np.eye(3)), "ram")))
    stream(0.3, wrench=True)
    assert len(states) == 1 and not node.core.stopped  # the stream flows: no stop
    stream(0.5, wrench=False)  # lost: past ft_loss_stop_s (0.2 s) the cell stops
    assert ros.spin_until(lambda: len(states) == 2, 2.0)
    state = decode_stop_state(states[1])
    assert state.stopped and state.cause == STOP_FT_FAULT and state.reason.startswith("ft_fault: /ft/wrench missing")
    assert "'place'" in state.reason and node.core.stopped
    raised = [s for e in events for s in e.status if s.name == "protective_stop"]
    assert [s.message for s in raised] == [STOP_FT_FAULT]
    missing_s = float({kv.key: kv.value for kv in raised[0].values}["requested"])
    assert 0.2 < missing_s < 0.3
    refused = _call(ros, reset)
    assert not refused.success and "still missing" in refused.message and node.core.stopped
    stream(0.05, wrench=True)
    assert _call(ros, reset).message == "released"
    assert ros.spin_until(lambda: len(states) == 3, 2.0) and not decode_stop_state(states[2]).stopped
