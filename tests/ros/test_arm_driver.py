"""arm_driver: core rules with plain numbers; the node on a real in-process Cell, checked against contract and core."""
from __future__ import annotations

import threading

import numpy as np
import pinocchio as pin
import pytest
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray

from facet0_ros.commands.run import TrialClient
from facet0_ros.cores.arm_driver import ArmDriverCore, CommandRejected
from facet0_ros.nodes.arm_driver_node import ArmDriverConfig, ArmDriverNode
from facet0_ros.plumbing.message_guard import rejection_log
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.devices.shm.clients import attach_cell_devices
from facet0_sim.devices.shm.server import ShmCellServer
from facet0_sim.robot import ARM_TORQUE_LIMITS, ArmKinematics
from msg_schemas.contract import load_contract

KINEMATICS = ArmKinematics.from_mjcf()


def test_core_rejects_bad_commands_and_clips_to_limits() -> None:
    core = ArmDriverCore(ArmDriverConfig(), KINEMATICS)
    with pytest.raises(CommandRejected, match="length 6, expected 7"):
        core.command([0.0] * 6, now_s=0.0)
    with pytest.raises(CommandRejected, match="non-finite"):
        core.command([0.0, np.nan, 0, 0, 0, 0, 0], now_s=0.0)
    torque = core.command([500.0, 0, 0, 0, 0, 0, -50.0], now_s=0.0)
    assert torque[0] == ARM_TORQUE_LIMITS[0] and torque[6] == -ARM_TORQUE_LIMITS[6]
    assert (core.rejected_commands, core.clipped_commands) == (2, 1)


def test_core_holds_once_when_the_command_goes_stale() -> None:
    core = ArmDriverCore(ArmDriverConfig(command_timeout_s=0.05), KINEMATICS)
    assert core.hold_torque(now_s=10.0) is None  # never commanded: already holding
    core.command(np.ones(7), now_s=10.0)
    assert core.hold_torque(now_s=10.04) is None
    assert np.array_equal(core.hold_torque(now_s=10.06), np.zeros(7))
    assert core.hold_torque(now_s=10.08) is None and core.stale_events == 1


def test_config_rejects_a_timeout_shorter_than_one_period() -> None:
    with pytest.raises(ValueError, match="command_timeout_s = 0.003 s is shorter than one period"):
        ArmDriverConfig(rate_hz=250.0, command_timeout_s=0.003)


@pytest.fixture
def arm_node(ros, cell):
    devices = in_process_devices(cell)
    return ros.add(ArmDriverNode(devices.arm, devices.gripper, KINEMATICS, context=ros.context))


def test_publishes_contract_topics_consistent_with_fk_and_the_cell(ros, cell, arm_node, run_cell) -> None:
    joints, poses, gripper = ros.collect("/joint_states"), ros.collect("/arm/ee_pose"), ros.collect("/gripper/state")
    # The pose of a reading may arrive just after its joint state: wait for a pair with one stamp.
    assert run_cell(ros, cell, 2.0, until=lambda: len(joints) >= 5 and gripper and
                    poses and any(p.header.stamp == joints[-1].header.stamp for p in poses))
    layout = load_contract().topic("/joint_states").layout
    msg = joints[-1]
    assert list(msg.name) == layout["name"] and len(msg.position) == len(msg.velocity) == len(msg.effort) == 7
    # The pose is FK of the joint positions published with it (same reading, same stamp).
    pose = next(p for p in reversed(poses) if p.header.stamp == msg.header.stamp)
    KINEMATICS.update(np.array(msg.position))
    position, rotation = KINEMATICS.tcp_pose()
    o = pose.pose.orientation
    assert pose.header.frame_id == "base_link"
    assert np.allclose([pose.pose.position.x, pose.pose.position.y, pose.pose.position.z], position, atol=1e-12)
    assert np.allclose(pin.Quaternion(o.w, o.x, o.y, o.z).toRotationMatrix(), rotation, atol=1e-9)
    # ... and agrees with the simulator's ground truth to encoder resolution (the arm holds still).
    assert np.linalg.norm(position - cell.tcp_pose()[0]) < 1e-3
    assert list(gripper[-1].name) == ["gripper_width"]
    assert gripper[-1].position[0] == pytest.approx(cell.gripper_width(), abs=1e-4)


def effort(torque) -> Float64MultiArray:
    return Float64MultiArray(data=[float(t) for t in torque])


def test_effort_command_moves_the_joint_and_goes_stale_to_zero(ros, cell, arm_node, run_cell) -> None:
    assert ros.wait_for_subscribers("/arm/effort_command")
    q0 = cell.arm_joint_positions()[0]
    command = np.array([4.0, 0, 0, 0, 0, 0, 0])
    for _ in range(40):  # 0.2 s of commands at the controller's 200 Hz
        ros.publish("/arm/effort_command", effort(command))
        run_cell(ros, cell, cell.config.control_period)
    assert np.allclose(cell.arm_applied_torque(), command, atol=1e-9)
    assert cell.arm_joint_positions()[0] > q0 + 1e-3  # a positive torque turns joint1 positively
    # No more commands: after command_timeout_s the driver commands zero torque (the arm holds).
    assert run_cell(ros, cell, 1.0, until=lambda: not np.any(cell.arm_applied_torque()))
    assert arm_node.core.stale_events == 1


def test_nan_and_wrong_length_commands_keep_the_last_safe_command(ros, cell, run_cell) -> None:
    devices = in_process_devices(cell)
    node = ros.add(ArmDriverNode(devices.arm, devices.gripper, KINEMATICS, context=ros.context,
                                 parameter_overrides={"command_timeout_s": 1.0}))
    assert ros.wait_for_subscribers("/arm/effort_command")
    good = np.array([0, 1.0, 0, 0, 0, 0, 0])
    ros.publish("/arm/effort_command", effort(good))
    assert run_cell(ros, cell, 0.1, until=lambda: np.allclose(cell.arm_applied_torque(), good))
    rejections = rejection_log(node).rejected  # the contract check turns them away before the core
    for rejected, bad in enumerate(([0, np.nan, 0, 0, 0, 0, 0], [1.0] * 6), start=1):
        ros.publish("/arm/effort_command", effort(bad))
        assert run_cell(ros, cell, 0.5, until=lambda: rejections["/arm/effort_command"] == rejected)
        assert np.allclose(cell.arm_applied_torque(), good)


def test_gripper_command_closes_the_fingers(ros, cell, arm_node, run_cell) -> None:
    assert ros.wait_for_subscribers("/gripper/command")
    width0 = cell.gripper_width()
    ros.publish("/gripper/command", Float64(data=0.0))
    assert run_cell(ros, cell, 2.0, until=lambda: cell.gripper_width() < width0 - 0.02)


def test_deactivate_zeroes_torque_and_ignores_commands_until_activated(ros, cell, arm_node, run_cell) -> None:
    assert ros.wait_for_subscribers("/arm/effort_command")
    ros.publish("/arm/effort_command", effort([2.0, 0, 0, 0, 0, 0, 0]))
    assert run_cell(ros, cell, 0.02, until=lambda: np.any(cell.arm_applied_torque()))
    arm_node.trigger_deactivate()
    assert not np.any(cell.arm_applied_torque())
    ros.publish("/arm/effort_command", effort([2.0, 0, 0, 0, 0, 0, 0]))
    run_cell(ros, cell, 0.05)
    assert not np.any(cell.arm_applied_torque()) and not arm_node.active
    joints = ros.collect("/joint_states")
    run_cell(ros, cell, 0.05)
    assert not joints  # lifecycle publishers are silent while inactive
    arm_node.trigger_activate()
    assert run_cell(ros, cell, 1.0, until=lambda: len(joints) > 2)
    assert not np.any(cell.arm_applied_torque())  # nothing stale followed after re-activation


def test_device_fault_deactivates_and_reports(ros, cell, run_cell) -> None:
    class FailingArm:
        def read_state(self):
            raise ConnectionError("arm link lost")

        def write_torque(self, torque) -> None:
            self.last = torque

    devices = in_process_devices(cell)
    node = ros.add(ArmDriverNode(FailingArm(), devices.gripper, KINEMATICS, context=ros.context))
    assert run_cell(ros, cell, 1.0, until=lambda: not node.active)
    assert "arm link lost" in node.fault
    client = TrialClient(ros.probe)  # what facet0 run reads: a deactivated node ends the run instead of a timeout
    assert ros.spin_until(lambda: "arm_driver" in client.device_faults, 5.0)
    assert client.device_faults["arm_driver"] == node.fault


def test_live_timeout_change(ros, arm_node) -> None:
    assert arm_node.set_parameters([Parameter("command_timeout_s", value=0.2)])[0].successful
    assert arm_node.core.config.command_timeout_s == 0.2
    assert not arm_node.set_parameters([Parameter("rate_hz", value=500.0)])[0].successful  # read-only


def test_core_senses_a_device_sample_once(cell) -> None:
    core = ArmDriverCore(ArmDriverConfig(), KINEMATICS)
    devices = in_process_devices(cell)
    arm, gripper = devices.arm.read_state(), devices.gripper.read_state()
    assert core.sense(arm, gripper) is not None
    assert core.sense(arm, gripper) is None and core.repeated_samples == 1  # same stamp: no new sample


@pytest.mark.parametrize("harness", ["ros", "ros_events"])
def test_on_shared_memory_devices_each_signalled_sample_is_one_loop_pass(request, harness, cell) -> None:
    ros = request.getfixturevalue(harness)
    with ShmCellServer(cell) as server, attach_cell_devices(server.name) as devices:
        # A 1 kHz timer would make five passes per 5 ms sample; the device's signal makes one.
        node = ros.add(ArmDriverNode(devices.arm, devices.gripper, KINEMATICS, context=ros.context,
                                     parameter_overrides={"rate_hz": 1000.0, "stamp_source": "device"}))
        joints = ros.collect("/joint_states")
        assert ros.wait_for_subscribers("/joint_states")
        ros.spin_for(0.2)
        assert joints == []  # nothing new has been published by the sim
        for count in range(1, 21):
            server.step()
            assert ros.spin_until(lambda: len(joints) == count, 2.0)
        ros.spin_for(0.1)
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in joints]
        passes = node.monitor.stats(0.0).ticks + 1
    assert len(joints) == passes == 20
    ros.spin_for(0.3)
    assert not [t for t in threading.enumerate() if t.name == "arm_driver-samples" and t.is_alive()]
    period = cell.config.control_period
    assert stamps == pytest.approx([period * k for k in range(1, 21)], abs=1e-9)  # each sample, in order, once
