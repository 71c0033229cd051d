"""safety_operator: row due now, one S_task step per decision, malformed chunks rejected, params from the cell."""
from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from facet0_ros.messages import to_msg
from facet0_ros.nodes.safety_operator_node import (
    ChunkExecutor,
    SafetyOperatorNode,
    SafetyOperatorNodeConfig,
    measured_state,
)
from facet0_ros.params import ParameterError
from facet0_ros.safety.safety_operator import SafetyConfig, SafetyOperator
from facet0_ros.wire import decode_target, encode_chunk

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
