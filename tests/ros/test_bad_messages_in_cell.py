"""Malformed messages on the contract topics of a running cell: each node rejects and counts them, the trial goes on."""
from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from lockstep_helpers import probe, start_trial
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from facet0_ros.lockstep import LockstepCell, LockstepConfig
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.message_guard import rejection_log


def nan_wrench(frame: str = "ft_sensor") -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.frame_id = frame
    msg.wrench.force.z = math.nan
    return msg


# what issue #9 saw bring the whole cell down, plus a wrong frame
BAD = (
    ("/joint_states", JointState()),
    ("/gripper/state", JointState()),
    ("/arm/effort_command", Float64MultiArray()),
    ("/ft/wrench", nan_wrench()),
    ("/ft/wrench", nan_wrench(frame="base_link")),
)


@pytest.mark.slow
def test_malformed_messages_are_rejected_by_every_subscriber_and_the_cell_keeps_working() -> None:
    holder: dict = {}
    config = LockstepConfig(task="ram", trial_timeout_s=30.0)
    with LockstepCell(config, extra_nodes=(probe(holder, "stranger"),)) as cell:
        node = holder["node"]
        publishers = {name: topics.create_publisher(node, name) for name, _ in BAD}
        poses = []
        topics.create_subscription(node, "/arm/ee_pose", lambda m: poses.append(
            np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])))
        start_trial(cell, node)
        for _ in range(20):  # a burst of every bad message over 1 s, mid-trial
            for name, msg in BAD:
                publishers[name].publish(msg)
            cell.run_for(0.05)
        moved_from = len(poses)
        cell.run_for(2.0)
        counts = {name: rejection_log(n).rejected for name, n in cell.nodes.items()}
        errors = {name: sum(rejection_log(n).callback_errors.values()) for name, n in cell.nodes.items()}
        state = cell.nodes["task_supervisor"].core.state

    assert all(n == 0 for n in errors.values()), errors  # nothing got through to a callback and failed there
    assert counts["hybrid_controller"]["/joint_states"] == 20 and counts["hybrid_controller"]["/ft/wrench"] == 40
    assert counts["hybrid_controller"]["/gripper/state"] == 20
    assert counts["safety_operator"]["/gripper/state"] == 20
    assert counts["arm_driver"]["/arm/effort_command"] == 20
    assert counts["coarse_policy"]["/ft/wrench"] == 40 and counts["coarse_policy"]["/joint_states"] == 0
    assert state == "running"  # the trial goes on
    travel = np.linalg.norm(poses[-1] - poses[moved_from])
    assert travel > 0.01, f"the arm stopped working ({travel * 1e3:.1f} mm in 2 s)"
