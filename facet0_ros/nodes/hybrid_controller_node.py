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

import math
import sys
from collections import deque
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np
from std_msgs.msg import Float64, Float64MultiArray

from facet0_ros.config.hybrid_controller import HybridControllerNodeConfig
from facet0_ros.control.hybrid_controller import (
    ControllerOutput,
    ControlMode,
    HybridController,
)
from facet0_ros.control.interpolation import SetpointInterpolator, tcp_state
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import RateMonitor, now_seconds
from facet0_ros.plumbing.lifecycle import DriverNode, run_node
from facet0_sim.robot import GRIPPER_MAX_WIDTH, ArmKinematics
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
HOLD = ControlMode()  # a protective stop holds in position on every axis


@dataclass(frozen=True)
class ControlCommand:
    """One period's output: (7,) N·m on top of gravity compensation, the gripper opening, the core's status,
    the (7,) setpoint the controller tracked this period and whether a protective stop held it."""

    torque: np.ndarray
    gripper: float
    output: ControllerOutput
    wrench_fresh: bool
    target_stale: bool
    setpoint: np.ndarray
    stopped: bool


class ControllerLoop:
    """Inputs -> interpolator -> hybrid controller, one period per ``step`` (no rclpy).

    Args:
        config: the node's settings.
        kinematics: the arm model (the controller updates it each step).
        latency_window: how many command latencies are kept for the percentiles.
    """

    def __init__(self, config: HybridControllerNodeConfig, kinematics: ArmKinematics,
                 latency_window: int = 1000) -> None:
        self.config = config
        self.kinematics = kinematics
        self.controller = HybridController(config.controller(), kinematics)
        self.interpolator = SetpointInterpolator(config.interpolation())
        self.latencies: deque[float] = deque(maxlen=latency_window)
        self.stale_wrench_steps = 0
        self.rejected_targets = 0
        self.ignored_targets = 0  # targets received while a protective stop was in force
        self.stopped = False  # survives reset(): only a release clears a stop
        self._hold_pending = False
        self.reset()

    def reset(self) -> None:
        """Trial start or deactivate: clear the reference; the next joint state restarts the setpoint."""
        self.controller.reset()
        self.interpolator = SetpointInterpolator(self.config.interpolation())
        self.mode = ControlMode()
        self._joints: tuple[np.ndarray, np.ndarray, float] | None = None  # (q, dq, received s)
        self._opening = 1.0
        self._wrench: tuple[np.ndarray, float, float] | None = None  # (w, stamp s, received s)
        self._pending: tuple[np.ndarray, float] | None = None  # (target (7,), observation stamp s)
        self._target_received = -math.inf

    def set_gains(self, config: HybridControllerNodeConfig) -> None:
        """Apply a live change: the scalar gains the controller reads every step take effect next period."""
        self.config = config
        self.controller.config = config.controller()

    def on_joint_state(self, q: Sequence[float], dq: Sequence[float], now_s: float) -> None:
        self._joints = (np.asarray(q, dtype=float), np.asarray(dq, dtype=float), now_s)

    def on_gripper_width(self, width_m: float) -> None:
        self._opening = min(max(width_m / GRIPPER_MAX_WIDTH, 0.0), 1.0)

    def on_wrench(self, wrench: Sequence[float], stamp_s: float, now_s: float) -> None:
        """(6,) [f N; tau N·m] environment on tool in the sensor frame, stamped ``stamp_s``."""
        self._wrench = (np.asarray(wrench, dtype=float), stamp_s, now_s)

    def on_target(self, target: np.ndarray, stamp_s: float, now_s: float) -> None:
        """A safe target (7,) [x y z rx ry rz gripper] from the observation at ``stamp_s``; applied next step.
        Ignored (counted) while a protective stop is in force."""
        if self.stopped:
            self.ignored_targets += 1
            return
        self._pending = (np.asarray(target, dtype=float), stamp_s)
        self._target_received = now_s

    def stop(self) -> None:
        """Protective stop: the next step holds the measured TCP at rest; targets are ignored until release()."""
        if not self.stopped:
            self.stopped = True
            self._hold_pending = True
        self._pending = None

    def release(self) -> None:
        """Clear the stop: the setpoint stays at the hold until the next target arrives."""
        self.stopped = False
        self._hold_pending = False

    def step_due_without_joints(self, now_s: float) -> bool:
        """No joint state within the last ``joint_state_timeout_s``: the loop is not running."""
        return self._joints is None or now_s - self._joints[2] > self.config.joint_state_timeout_s

    def target_stale(self, now_s: float) -> bool:
        return now_s - self._target_received > self.config.target_timeout_s

    def step(self, now_s: float) -> ControlCommand | None:
        """One period at ``now_s``; None without fresh joint states (nothing is commanded)."""
        if self.step_due_without_joints(now_s):
            return None
        q, dq, _ = self._joints
        if not self.interpolator.active or self._hold_pending:
            self.kinematics.update(q)
            self.interpolator.reset(tcp_state(*self.kinematics.tcp_pose(), self._opening))
            self._hold_pending = False
        if self._pending is not None:
            target, stamp_s = self._pending
            self._pending = None
            self.interpolator.set_target(target)
            self.latencies.append(now_s - stamp_s)
        setpoint = self.interpolator.step()
        wrench, stamp, fresh = self._wrench_input(now_s)
        mode = HOLD if self.stopped else self.mode
        output = self.controller.step(q, dq, setpoint[:6], wrench, stamp, mode, now_s,
                                      wrench_valid=fresh, target_twist=self.interpolator.twist,
                                      commanded_pose=self.interpolator.target[:6])
        return ControlCommand(output.torque, float(setpoint[6]), output, fresh, self.target_stale(now_s),
                              setpoint, self.stopped)

    def wrench_stream_lost(self, now_s: float) -> bool:
        """A wrench stream that had started is older than ``wrench_timeout_s``: the force axes hold position."""
        return self._wrench is not None and now_s - self._wrench[2] > self.config.wrench_timeout_s

    def _wrench_input(self, now_s: float) -> tuple[np.ndarray, float, bool]:
        if self._wrench is None or now_s - self._wrench[2] > self.config.wrench_timeout_s:
            self.stale_wrench_steps += 1
            return np.full(6, np.nan), math.nan, False
        return self._wrench[0], self._wrench[1], True

    def latency_percentiles(self) -> tuple[float, float]:
        """s, p50 and p99 of observation -> first executed command (NaN before the first)."""
        if not self.latencies:
            return math.nan, math.nan
        values = np.asarray(self.latencies)
        return float(np.percentile(values, 50)), float(np.percentile(values, 99))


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
