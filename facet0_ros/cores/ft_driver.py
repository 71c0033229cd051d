"""ft_driver's core (no rclpy): samples to processed wrenches, the message."""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from geometry_msgs.msg import WrenchStamped

from facet0_ros.config.ft_driver import FTDriverConfig
from facet0_ros.drivers.ft_processing import FTProcessor, ProcessedWrench
from facet0_sim.devices.interfaces import WrenchSample
from facet0_sim.robot import FT_SITE, ArmKinematics
from msg_schemas.contract import load_contract

WRENCH = "/ft/wrench"


class FTDriverCore:
    """Sensor orientation from joint positions, and raw samples -> contact wrench, without ROS.

    Args:
        config: the driver settings.
        kinematics: the arm's Pinocchio model (FK of ``ft_site``).
    """

    def __init__(self, config: FTDriverConfig, kinematics: ArmKinematics) -> None:
        self.config = config
        self.processor = FTProcessor(config.processing())
        self._kinematics = kinematics
        self._rotation: np.ndarray | None = None
        self._rotation_time = -math.inf
        self._last_stamp = -math.inf
        self._last_new_s: float | None = None  # node time a new sample was last read (None: not yet)
        self._last_usable_s = -math.inf  # node time a usable sample was last processed
        self._unusable = ""  # why the latest new samples were not usable ("" if they were or no device fault)
        self.invalid_samples = 0
        self.saturated_samples = 0
        self.missing_orientation = 0
        self.tared = False

    def update_joint_positions(self, positions: Sequence[float], now_s: float) -> None:
        """New joint positions (7,) rad at node time ``now_s``: recompute the sensor orientation."""
        self._kinematics.update(np.asarray(positions, dtype=np.float64))
        self._rotation = self._kinematics.frame_pose(FT_SITE)[1].copy()
        self._rotation_time = now_s

    def sensor_rotation(self, now_s: float) -> np.ndarray | None:
        """(3, 3) sensor orientation in the base frame, or None if unknown or stale at ``now_s``."""
        if self._rotation is None or now_s - self._rotation_time > self.config.joint_state_timeout_s:
            return None
        return self._rotation

    def step(self, sample: WrenchSample, now_s: float) -> ProcessedWrench | None:
        """Process one raw sample; None when there is nothing new and valid to publish."""
        if sample.stamp == self._last_stamp:
            return None  # the device has not produced a new sample since the last read
        self._last_new_s = now_s
        rotation = self.sensor_rotation(now_s)
        if rotation is None:
            self.missing_orientation += 1
            self._unusable = ""  # not the device's fault: /joint_states is stale (a WARN of its own)
            return None
        self._last_stamp = sample.stamp
        if sample.saturated:  # the reading underestimates the load: missing, and kept out of filter and tare
            self.saturated_samples += 1
            self._unusable = "saturated"
            return None
        result = self.processor.process(sample, rotation)
        if not result.valid:
            self.invalid_samples += 1
            self._unusable = "invalid (NaN, inf or stale)"
            return None
        self.tared = result.tared
        self._last_usable_s, self._unusable = now_s, ""
        return result

    def stream_fault(self, now_s: float) -> str:
        """Why the stream is faulty at node time ``now_s`` ("" if it is not, or has not started): no new
        sample, or only unusable ones, for longer than ``stream_timeout_s``."""
        if self._last_new_s is None:
            return ""
        timeout = self.config.stream_timeout_s
        silent = now_s - self._last_new_s
        if silent > timeout:
            return f"F/T stream stopped: no new sample for {silent:.3g} s (stream_timeout_s {timeout:g} s)"
        unusable = now_s - self._last_usable_s
        if self._unusable and unusable > timeout:
            return (f"no usable F/T sample for {unusable:.3g} s (stream_timeout_s {timeout:g} s): samples "
                    f"{self._unusable}")
        return ""

    def request_tare(self) -> None:
        self.processor.request_tare()


def wrench_msg(result: ProcessedWrench, stamp: Any) -> Any:
    """``/ft/wrench`` of one processed sample."""
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = load_contract().topic(WRENCH).frame
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = result.wrench.tolist()
    return msg
