"""arm_driver: joint states, TCP pose (Pinocchio FK) and gripper state from the arm devices; forwards torque commands.

Core (:class:`ArmDriverCore`, no rclpy): validates and clips torque commands, decides when a command
is stale (then zero torque: the arm holds under its own gravity compensation), computes the TCP pose
and the gripper's finger velocity. Node (:class:`ArmDriverNode`): reads the devices every period,
publishes ``/joint_states``, ``/arm/ee_pose``, ``/gripper/state``, subscribes
``/arm/effort_command`` and ``/gripper/command``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from facet0_ros.config.arm_driver import ArmDriverConfig
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.devices.interfaces import (
    ArmDevice,
    ArmState,
    GripperDevice,
    GripperState,
)
from facet0_sim.robot import ARM_JOINT_NAMES, ARM_TORQUE_LIMITS, ArmKinematics
from msg_schemas.params import schema_of

NODE_NAME = "arm_driver"
EFFORT_COMMAND = "/arm/effort_command"
GRIPPER_COMMAND = "/gripper/command"



SCHEMA = schema_of(NODE_NAME, ArmDriverConfig)


class CommandRejected(ValueError):
    """A command the driver refuses to forward (wrong length, NaN); the last safe command stands."""


@dataclass(frozen=True)
class ArmReading:
    """One pass of the arm driver's sensing.

    Args:
        arm, gripper: the device samples.
        tcp_position: (3,) m, TCP in the base frame.
        tcp_quaternion: (4,) [x y z w], TCP orientation in the base frame.
        gripper_velocity: m/s, rate of change of the finger opening (0 on the first reading).
    """

    arm: ArmState
    gripper: GripperState
    tcp_position: np.ndarray
    tcp_quaternion: np.ndarray
    gripper_velocity: float


class ArmDriverCore:
    """The arm driver's rules, without ROS.

    Args:
        config: the driver settings.
        kinematics: Pinocchio model of the arm (FK of the TCP).
        torque_limits: (7,) N·m, commands are clipped to ± these.
    """

    def __init__(
        self, config: ArmDriverConfig, kinematics: ArmKinematics, torque_limits: np.ndarray = ARM_TORQUE_LIMITS
    ) -> None:
        self.config = config
        self._kinematics = kinematics
        self._limits = np.asarray(torque_limits, dtype=np.float64)
        self._command_time = -math.inf
        self._holding = True
        self._last_gripper: GripperState | None = None
        self._last_arm_stamp = -math.inf
        self.repeated_samples = 0
        self.rejected_commands = 0
        self.clipped_commands = 0
        self.stale_events = 0

    def sense(self, arm: ArmState, gripper: GripperState) -> ArmReading | None:
        """FK of the TCP at the arm's joint positions, and the finger velocity by finite difference.

        None for a sample already sensed (same device stamp): a driver reading faster than the
        device publishes must not publish it again.
        """
        if arm.stamp == self._last_arm_stamp:
            self.repeated_samples += 1
            return None
        self._last_arm_stamp = arm.stamp
        self._kinematics.update(arm.position)
        position, rotation = self._kinematics.tcp_pose()
        quaternion = pin.Quaternion(rotation).coeffs().copy()  # [x y z w]
        velocity = 0.0
        last = self._last_gripper
        if last is not None and gripper.stamp > last.stamp:
            velocity = (gripper.width - last.width) / (gripper.stamp - last.stamp)
        self._last_gripper = gripper
        return ArmReading(arm, gripper, position.copy(), quaternion, velocity)

    def command(self, torque: Sequence[float], now_s: float) -> np.ndarray:
        """Accept an effort command at ``now_s``; the (7,) N·m torque to write, clipped to the limits.

        Raises:
            CommandRejected: on a wrong length or a non-finite entry.
        """
        array = np.asarray(torque, dtype=np.float64)
        if array.shape != self._limits.shape:
            self.rejected_commands += 1
            raise CommandRejected(f"{EFFORT_COMMAND}.data: length {array.size}, expected {self._limits.size}")
        if not np.all(np.isfinite(array)):
            self.rejected_commands += 1
            raise CommandRejected(f"{EFFORT_COMMAND}.data: non-finite entries {array.tolist()}")
        clipped = np.clip(array, -self._limits, self._limits)
        if not np.array_equal(clipped, array):
            self.clipped_commands += 1
        self._command_time = now_s
        self._holding = False
        return clipped

    def hold_torque(self, now_s: float) -> np.ndarray | None:
        """Zero torque when the last command has just gone stale (once per stale episode), else None."""
        if self._holding or now_s - self._command_time <= self.config.command_timeout_s:
            return None
        self._holding = True
        self.stale_events += 1
        return np.zeros_like(self._limits)

    def clear(self) -> None:
        """Forget the last command (on deactivate): nothing stale is followed on re-activate."""
        self._command_time = -math.inf
        self._holding = True

    @staticmethod
    def gripper_opening(opening: float) -> float:
        """A gripper command as an opening in [0 closed, 1 open], clipped.

        Raises:
            CommandRejected: on a non-finite opening.
        """
        if not math.isfinite(opening):
            raise CommandRejected(f"{GRIPPER_COMMAND}.data: {opening} is not finite")
        return min(max(float(opening), 0.0), 1.0)


def reading_messages(reading: ArmReading, stamp: Any, gripper_stamp: Any) -> tuple[Any, Any, Any]:
    """``/joint_states``, ``/arm/ee_pose`` and ``/gripper/state`` of one reading (arm and gripper header stamps)."""
    arm, gripper = reading.arm, reading.gripper
    joints = JointState(name=list(ARM_JOINT_NAMES), position=arm.position, velocity=arm.velocity, effort=arm.effort)
    joints.header.stamp = stamp
    pose = PoseStamped()
    pose.header.stamp, pose.header.frame_id = stamp, topics.topic_spec("/arm/ee_pose").frame
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = reading.tcp_position.tolist()
    q = pose.pose.orientation
    q.x, q.y, q.z, q.w = reading.tcp_quaternion.tolist()
    state = JointState(name=["gripper_width"], position=[gripper.width], velocity=[reading.gripper_velocity],
                       effort=[1.0 if gripper.grasping else 0.0])
    state.header.stamp = gripper_stamp
    return joints, pose, state


class ArmDriverNode(DriverNode):
    """The arm driver as a lifecycle node.

    Args:
        arm: the arm device.
        gripper: the gripper device.
        kinematics: the arm's Pinocchio model (built from the robot MJCF when None).
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(
        self,
        arm: ArmDevice,
        gripper: GripperDevice,
        kinematics: ArmKinematics | None = None,
        *,
        context: Any = None,
        parameter_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self._arm = arm
        self._gripper = gripper
        self._kinematics = kinematics or ArmKinematics.from_mjcf()
        self.core: ArmDriverCore | None = None
        super().__init__(NODE_NAME, SCHEMA, ArmDriverConfig, "rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _sample_device(self) -> Any:
        return self._arm

    def _configure(self, config: ArmDriverConfig) -> None:
        self.core = ArmDriverCore(config, self._kinematics)
        self._joint_states = topics.create_publisher(self, "/joint_states")
        self._ee_pose = topics.create_publisher(self, "/arm/ee_pose")
        self._gripper_state = topics.create_publisher(self, "/gripper/state")
        self._command_subscriptions = [
            topics.create_subscription(self, EFFORT_COMMAND, self._on_effort_command),
            topics.create_subscription(self, GRIPPER_COMMAND, self._on_gripper_command),
        ]

    def _on_config_change(self, config: ArmDriverConfig) -> None:
        if self.core is not None:
            self.core.config = config

    def _monitored_inputs(self, config: ArmDriverConfig) -> Mapping[str, float]:
        return {EFFORT_COMMAND: config.command_timeout_s}

    def _diagnostic_values(self) -> Mapping[str, Any]:
        core = self.core
        return {"rejected_commands": core.rejected_commands, "clipped_commands": core.clipped_commands,
                "stale_command_events": core.stale_events, "repeated_samples": core.repeated_samples} if core else {}

    def _step(self, now_s: float) -> None:
        hold = self.core.hold_torque(now_s)
        if hold is not None:
            self._arm.write_torque(hold)
            self.get_logger().warning(
                f"{EFFORT_COMMAND} stale for > {self.config.command_timeout_s} s: zero torque (holding)")
        reading = self.core.sense(self._arm.read_state(), self._gripper.read_state())
        if reading is not None:
            self._publish(reading)

    def _publish(self, reading: ArmReading) -> None:
        source = self.config.stamp_source
        joints, pose, state = reading_messages(reading, stamp_msg(self, source, reading.arm.stamp),
                                               stamp_msg(self, source, reading.gripper.stamp))
        self._joint_states.publish(joints)
        self._ee_pose.publish(pose)
        self._gripper_state.publish(state)

    def _on_effort_command(self, msg: Any) -> None:
        if not self.active:
            return
        now_s = now_seconds(self)
        try:
            torque = self.core.command(msg.data, now_s)
        except CommandRejected as error:
            self.get_logger().error(f"rejected: {error}; keeping the last command",
                                    throttle_duration_sec=1.0)
            return
        self.monitor.input_received(EFFORT_COMMAND, now_s)
        self._arm.write_torque(torque)

    def _on_gripper_command(self, msg: Any) -> None:
        if not self.active:
            return
        try:
            self._gripper.command(self.core.gripper_opening(msg.data))
        except CommandRejected as error:
            self.get_logger().error(f"rejected: {error}", throttle_duration_sec=1.0)

    def _safe_stop(self) -> None:
        if self.core is not None:
            self.core.clear()
            self._arm.write_torque(np.zeros(len(ARM_JOINT_NAMES)))

    def _cleanup(self) -> None:
        for subscription in self._command_subscriptions:
            self.destroy_subscription(subscription)
        for publisher in (self._joint_states, self._ee_pose, self._gripper_state):
            self.destroy_lifecycle_publisher(publisher)
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``arm_driver --ros-args --params-file params/arm_driver.yaml``: attach the cell's devices and spin."""
    return run_node(SCHEMA, lambda devices: ArmDriverNode(devices.arm, devices.gripper), args,
                    needs_devices=True)
