"""Malformed messages on contract topics are rejected, counted in /diagnostics, and never take a node down."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, WrenchStamped
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Float64MultiArray

from facet0_ros.nodes.hybrid_controller_node import HybridControllerNode
from facet0_ros.nodes.safety_operator_node import SafetyOperatorNode
from facet0_ros.plumbing.diagnostics import DIAGNOSTICS_TOPIC
from facet0_ros.plumbing.message_guard import (
    MessageRejected,
    check_message,
    guard,
    rejection_log,
)
from facet0_sim.robot import HOME_POSTURE
from msg_schemas.contract import load_contract

JOINTS = [f"joint{i}" for i in range(1, 8)]


def spec(name: str):
    return load_contract().topic(name)


def joint_state(**fields):
    values = {"name": JOINTS, "position": HOME_POSTURE.tolist(), "velocity": [0.0] * 7, "effort": [0.0] * 7}
    return JointState(**{**values, **fields})


def wrench(fz: float = 0.0, frame: str = "ft_sensor"):
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.wrench.force.z = fz
    return msg


def test_good_messages_pass_the_contract_check():
    pose = PoseStamped()
    pose.header.frame_id = "base_link"
    pose.pose.orientation.w = 1.0
    check_message(spec("/joint_states"), joint_state())
    check_message(spec("/joint_states"), joint_state(velocity=[], effort=[]))  # optional fields may be empty
    check_message(spec("/ft/wrench"), wrench(12.0))
    check_message(spec("/arm/ee_pose"), pose)
    check_message(spec("/arm/effort_command"), Float64MultiArray(data=[0.1] * 7))
    check_message(spec("/gripper/command"), Float64(data=0.5))


@pytest.mark.parametrize("topic, make, reason", [
    ("/joint_states", lambda: joint_state(name=[], position=[], velocity=[], effort=[]), r"name = \[\]"),
    ("/joint_states", lambda: joint_state(position=[0.0] * 6), "position has 6 values, expected 7"),
    ("/joint_states", lambda: joint_state(effort=[0.0] * 3), "effort has 3 values, expected 7"),
    ("/joint_states", lambda: joint_state(position=[0.0] * 6 + [math.nan]), r"position\[6\] = nan is not finite"),
    ("/gripper/state", lambda: joint_state(), "expected \\['gripper_width'\\]"),
    ("/ft/wrench", lambda: wrench(math.nan), r"wrench\[2\] = nan is not finite"),
    ("/ft/wrench", lambda: wrench(1.0, frame="tcp"), "header.frame_id = 'tcp', expected 'ft_sensor'"),
])
def test_a_malformed_message_is_rejected_naming_the_field(topic, make, reason):
    with pytest.raises(MessageRejected, match=reason):
        check_message(spec(topic), make())


def test_effort_commands_images_and_poses_are_checked_for_shape_and_meaning():
    with pytest.raises(MessageRejected, match="data has 0 values, expected 7"):
        check_message(spec("/arm/effort_command"), Float64MultiArray())
    with pytest.raises(MessageRejected, match="is not finite"):
        check_message(spec("/gripper/command"), Float64(data=math.inf))
    pose = PoseStamped()
    pose.header.frame_id = "base_link"
    pose.pose.orientation.w = 0.0  # the default is the identity
    with pytest.raises(MessageRejected, match="norm 0, expected a unit quaternion"):
        check_message(spec("/arm/ee_pose"), pose)
    image = Image(height=2, width=2, step=6, encoding="rgb8", data=bytes(10))
    image.header.frame_id = "wrist_optical"
    with pytest.raises(MessageRejected, match="data has 10 values, expected 12"):
        check_message(spec("/camera/wrist/image_raw"), image)
    image.encoding = "bgr8"
    with pytest.raises(MessageRejected, match="encoding = 'bgr8', expected 'rgb8'"):
        check_message(spec("/camera/wrist/image_raw"), image)


def _status(diagnostics: list, node_name: str) -> dict[str, str]:
    for msg in reversed(diagnostics):
        for status in msg.status:
            if status.name == node_name:
                return {kv.key: kv.value for kv in status.values}
    return {}


def test_the_controller_survives_every_malformed_input_counts_them_and_keeps_commanding(ros):
    node = ros.add(HybridControllerNode(context=ros.context))
    efforts, diagnostics = ros.collect("/arm/effort_command"), ros.collect(DIAGNOSTICS_TOPIC)
    assert ros.wait_for_subscribers("/joint_states") and ros.wait_for_subscribers("/ft/wrench")
    assert ros.wait_for_subscribers("/gripper/state")
    bad = [("/joint_states", joint_state(name=[], position=[], velocity=[], effort=[])),
           ("/gripper/state", joint_state(name=[], position=[], velocity=[], effort=[])),
           ("/ft/wrench", wrench(math.nan)),
           ("/joint_states", joint_state(position=[math.inf] * 7))]
    for topic, msg in bad:
        ros.publish(topic, msg)
        ros.spin_for(0.02)
    ros.publish("/arm/effort_command", Float64MultiArray())  # a node's own output topic, from a stranger
    ros.spin_for(0.02)
    count = len(efforts)
    for _ in range(5):
        ros.publish("/joint_states", joint_state())
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: len(efforts) >= count + 5, 5.0)  # alive and commanding
    assert all(len(m.data) == 7 and np.isfinite(m.data).all() for m in efforts)
    assert ros.spin_until(lambda: _status(diagnostics, node.get_name()).get("rejected_messages") == "4", 5.0)
    values = _status(diagnostics, node.get_name())
    assert values["rejected_messages./joint_states"] == "2" and values["rejected_messages./ft/wrench"] == "1"
    assert values["rejected_messages./gripper/state"] == "1" and values["callback_errors"] == "0"


def test_the_safety_operator_survives_an_empty_gripper_state(ros):
    node = ros.add(SafetyOperatorNode(context=ros.context))
    diagnostics = ros.collect(DIAGNOSTICS_TOPIC)
    assert ros.wait_for_subscribers("/gripper/state")
    ros.publish("/gripper/state", joint_state(name=["gripper_width"], position=[], velocity=[], effort=[]))
    ros.spin_for(0.05)
    assert ros.spin_until(lambda: _status(diagnostics, node.get_name()).get("rejected_messages") == "1", 5.0)
    assert _status(diagnostics, node.get_name())["rejected_messages./gripper/state"] == "1"
    assert node.active


class _Logger:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def warning(self, line: str) -> None:
        self.lines.append(line)

    error = warning


class _Node:
    def __init__(self) -> None:
        self.logger = _Logger()

    def get_logger(self) -> _Logger:
        return self.logger


def test_a_callback_that_raises_is_counted_and_logged_once_a_second_and_the_next_message_is_handled():
    node, handled = _Node(), []

    def callback(msg) -> None:
        if msg.data < 0:
            raise ValueError("negative opening")
        handled.append(msg.data)

    guarded = guard(node, spec("/gripper/command"), callback)
    for value in (-1.0, -2.0, 0.5):
        guarded(Float64(data=value))
    guarded(Float64(data=math.nan))
    log = rejection_log(node)
    assert handled == [0.5]
    assert log.diagnostic_values() == {"rejected_messages": 1, "callback_errors": 2,
                                       "rejected_messages./gripper/command": 1,
                                       "callback_errors./gripper/command": 2}
    assert len(node.logger.lines) == 1 and "ValueError: negative opening" in node.logger.lines[0]
