"""hybrid_controller: the 200 Hz hybrid force–position loop from the safety target, the F/T and the joint states.

Core (:class:`ControllerLoop`, no rclpy): keeps the latest inputs with their arrival times, runs
the ``SetpointInterpolator`` toward the latest safe target and the ``HybridController`` in the mode
of the sub-goal in force (``ControlMode`` from ``/task/subgoal``, task frame rotation included), as
``facet0_ros.cell_loop`` wires them per tick. Stale inputs: a wrench older than ``wrench_timeout_s``
is missing (the controller's force axes hold the pose they had, never pushed blind); a target older
than ``target_timeout_s`` is not replaced by anything (the last safe target holds); joint states
older than ``joint_state_timeout_s`` stop the loop (no command: the arm driver's own timeout then
commands zero torque). Node (:class:`HybridControllerNode`): one control step per ``/joint_states``
sample (sense -> compute -> command with no extra period of delay, as a ros2_control read/update/write
loop; the arm driver publishes at the control rate), publishing ``/arm/effort_command`` and
``/gripper/command``; the lifecycle timer at ``rate_hz`` is the watchdog that counts periods without
a fresh joint state. The control step's own period statistics are the ``control_*`` diagnostics.
Scalar gains change live through ``set_parameters``.

Protective stop (the latched ``/safety/stop_state``): on the first step after the stop the setpoint
is reset to the measured TCP at rest (zero velocity) and held there in position on every axis (force
axes stop pressing; the mode blends over ``blend_time``); ``/safety/target`` is ignored (counted)
until the state turns released, after which the next target is followed from the hold. A stop state
that cannot be decoded is taken as a stop.
"""
from __future__ import annotations

import sys
from typing import Any, Mapping, Sequence

from std_msgs.msg import Float64, Float64MultiArray

from facet0_ros.config.hybrid_controller import HybridControllerNodeConfig
from facet0_ros.control.hybrid_controller import (
    ControlMode,
)
from facet0_ros.cores.hybrid_controller import ControlCommand, ControllerLoop
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import RateMonitor, now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode, run_node
from facet0_sim.robot import ArmKinematics
from msg_schemas.params import schema_of
from msg_schemas.wire import (
    STOP_STATE,
    SUBGOAL,
    TRIAL,
    ChunkError,
    decode_stop_state,
    decode_subgoal,
    decode_target,
)

NODE_NAME = "hybrid_controller"
TARGET = "/safety/target"
WRENCH = "/ft/wrench"
JOINT_STATES = "/joint_states"
GRIPPER_STATE = "/gripper/state"
EFFORT = "/arm/effort_command"
GRIPPER_COMMAND = "/gripper/command"
SCHEMA = schema_of(NODE_NAME, HybridControllerNodeConfig)


def _seconds(stamp: Any) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


class HybridControllerNode(DriverNode):
    """The hybrid controller as a lifecycle node.

    Args:
        kinematics: the arm's Pinocchio model (built from the robot MJCF when None).
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(self, kinematics: ArmKinematics | None = None, *, context: Any = None,
                 parameter_overrides: Mapping[str, Any] | None = None) -> None:
        self._kinematics = kinematics or ArmKinematics.from_mjcf()
        self.core: ControllerLoop | None = None
        self.last_command: ControlCommand | None = None
        super().__init__(NODE_NAME, SCHEMA, HybridControllerNodeConfig, "rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _configure(self, config: HybridControllerNodeConfig) -> None:
        self.core = ControllerLoop(config, self._kinematics)
        self.control_monitor = RateMonitor(config.rate_hz)
        self.watchdog_misses = 0
        self._effort = topics.create_publisher(self, EFFORT)
        self._gripper = topics.create_publisher(self, GRIPPER_COMMAND)
        self._inputs = [
            topics.create_subscription(self, TARGET, self._on_target),
            topics.create_subscription(self, WRENCH, self._on_wrench),
            topics.create_subscription(self, JOINT_STATES, self._on_joint_states, latest_only=True),
            topics.create_subscription(self, GRIPPER_STATE, self._on_gripper_state),
            topics.create_subscription(self, SUBGOAL, self._on_subgoal),
            topics.create_subscription(self, TRIAL, self._on_trial),
            topics.create_subscription(self, STOP_STATE, self._on_stop_state),
        ]

    def _on_config_change(self, config: HybridControllerNodeConfig) -> None:
        if self.core is not None:
            self.core.set_gains(config)

    def _monitored_inputs(self, config: HybridControllerNodeConfig) -> Mapping[str, float]:
        return {JOINT_STATES: config.joint_state_timeout_s, WRENCH: config.wrench_timeout_s,
                TARGET: config.target_timeout_s}

    def _diagnostic_fault(self) -> str:
        fault = super()._diagnostic_fault()
        if fault or self.core is None or not self.active or not self.core.wrench_stream_lost(now_seconds(self)):
            return fault
        return (f"{WRENCH} older than wrench_timeout_s = {self.config.wrench_timeout_s} s: "
                "every force axis holds position")

    def _diagnostic_values(self) -> Mapping[str, Any]:
        core = self.core
        if core is None:
            return {}
        p50, p99 = core.latency_percentiles()
        control = self.control_monitor.stats(now_seconds(self))
        return {"command_latency_p50_s": p50, "command_latency_p99_s": p99,
                "control_rate_hz": control.rate_hz, "control_period_p50_s": control.period_p50_s,
                "control_period_p99_s": control.period_p99_s, "control_deadline_misses": control.deadline_misses,
                "control_steps": control.ticks, "watchdog_misses": self.watchdog_misses,
                "stale_wrench_steps": core.stale_wrench_steps, "rejected_targets": core.rejected_targets,
                "protective_stop": core.stopped, "ignored_targets": core.ignored_targets}

    def _step(self, now_s: float) -> None:
        """Watchdog: a period without a fresh joint state commands nothing (the arm driver then holds)."""
        if self.core.step_due_without_joints(now_s):
            self.watchdog_misses += 1

    def _control(self, now_s: float) -> None:
        self.control_monitor.tick(now_s)
        command = self.core.step(now_s)
        self.last_command = command
        if command is None:
            return
        self._effort.publish(Float64MultiArray(data=command.torque.tolist()))
        self._gripper.publish(Float64(data=command.gripper))

    def _on_target(self, msg: Any) -> None:
        now_s = now_seconds(self)
        try:
            target = decode_target(msg)
        except ChunkError as error:
            self.core.rejected_targets += 1
            self.get_logger().error(f"rejected {TARGET}: {error}; the last target holds", throttle_duration_sec=1.0)
            return
        self.core.on_target(target, _seconds(msg.header.stamp), now_s)
        self.monitor.input_received(TARGET, now_s)

    def _on_wrench(self, msg: Any) -> None:
        now_s = now_seconds(self)
        f, t = msg.wrench.force, msg.wrench.torque
        self.core.on_wrench((f.x, f.y, f.z, t.x, t.y, t.z), _seconds(msg.header.stamp), now_s)
        self.monitor.input_received(WRENCH, now_s)

    def _on_joint_states(self, msg: Any) -> None:
        now_s = now_seconds(self)
        self.core.on_joint_state(msg.position, msg.velocity, now_s)
        self.monitor.input_received(JOINT_STATES, now_s)
        if self.active:
            self._control(now_s)

    def _on_gripper_state(self, msg: Any) -> None:
        if msg.position:
            self.core.on_gripper_width(float(msg.position[0]))

    def _on_subgoal(self, msg: Any) -> None:
        try:
            command = decode_subgoal(msg)
            self.core.mode = ControlMode.from_subgoal(command.subgoal, command.task_rotation)
        except ValueError as error:
            self.get_logger().error(f"{SUBGOAL}: {error}; keeping the current mode")

    def _on_trial(self, msg: Any) -> None:
        if msg.name == "start" and self.core is not None:
            self.core.reset()

    def _on_stop_state(self, msg: Any) -> None:
        try:
            stopped = decode_stop_state(msg).stopped
        except ValueError as error:
            self.get_logger().error(f"{STOP_STATE}: {error}; taken as a protective stop", throttle_duration_sec=1.0)
            stopped = True
        if stopped and not self.core.stopped:
            self.get_logger().warning("protective stop: holding the measured pose")
        if stopped:
            self.core.stop()
        elif self.core.stopped:
            self.core.release()
            self.get_logger().info("protective stop cleared")

    def _safe_stop(self) -> None:
        if self.core is not None:
            self.core.reset()

    def _cleanup(self) -> None:
        for subscription in self._inputs:
            self.destroy_subscription(subscription)
        self.destroy_lifecycle_publisher(self._effort)
        self.destroy_lifecycle_publisher(self._gripper)
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``hybrid_controller --ros-args --params-file params/hybrid_controller.yaml``."""
    return run_node(SCHEMA, HybridControllerNode, args=args)


if __name__ == "__main__":
    sys.exit(main())
