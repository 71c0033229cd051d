"""arm_driver's core (no rclpy): device readings, command checks, messages."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pinocchio as pin
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from facet0_ros.config.arm_driver import ArmDriverConfig
from facet0_sim.devices.interfaces import (
    ArmState,
    GripperState,
)
from facet0_sim.robot import ARM_JOINT_NAMES, ARM_TORQUE_LIMITS, ArmKinematics
from msg_schemas.contract import load_contract

EFFORT_COMMAND = "/arm/effort_command"
GRIPPER_COMMAND = "/gripper/command"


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
    pose.header.stamp, pose.header.frame_id = stamp, load_contract().topic("/arm/ee_pose").frame
    pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = reading.tcp_position.tolist()
    q = pose.pose.orientation
    q.x, q.y, q.z, q.w = reading.tcp_quaternion.tolist()
    state = JointState(name=["gripper_width"], position=[gripper.width], velocity=[reading.gripper_velocity],
                       effort=[1.0 if gripper.grasping else 0.0])
    state.header.stamp = gripper_stamp
    return joints, pose, state
