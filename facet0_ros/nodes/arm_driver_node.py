"""arm_driver: joint states, TCP pose (Pinocchio FK) and gripper state from the arm devices; forwards torque commands.

Core (:class:`ArmDriverCore`, no rclpy): validates and clips torque commands, decides when a command
is stale (then zero torque: the arm holds under its own gravity compensation), computes the TCP pose
and the gripper's finger velocity. Node (:class:`ArmDriverNode`): reads the devices every period,
publishes ``/joint_states``, ``/arm/ee_pose``, ``/gripper/state``, subscribes
``/arm/effort_command`` and ``/gripper/command``.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from facet0_ros.config.arm_driver import ArmDriverConfig
from facet0_ros.cores.arm_driver import (
    EFFORT_COMMAND,
    GRIPPER_COMMAND,
    ArmDriverCore,
    ArmReading,
    CommandRejected,
    reading_messages,
)
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.devices.interfaces import (
    ArmDevice,
    GripperDevice,
)
from facet0_sim.robot import ARM_JOINT_NAMES, ArmKinematics
from msg_schemas.params import schema_of

NODE_NAME = "arm_driver"


SCHEMA = schema_of(NODE_NAME, ArmDriverConfig)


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
