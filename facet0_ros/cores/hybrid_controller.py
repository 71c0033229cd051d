"""hybrid_controller's loop (no rclpy): inputs to torque commands."""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from facet0_ros.config.hybrid_controller import HybridControllerNodeConfig
from facet0_ros.control.hybrid_controller import (
    ControllerOutput,
    ControlMode,
    HybridController,
)
from facet0_ros.control.interpolation import SetpointInterpolator, tcp_state
from facet0_sim.robot import GRIPPER_MAX_WIDTH, ArmKinematics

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
