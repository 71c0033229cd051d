"""ft_driver: the wrist wrench on /ft/wrench (tared, tool-gravity compensated, filtered) and the tare service.

Core (:class:`FTDriverCore`, no rclpy): keeps the sensor orientation from FK of the latest
``/joint_states`` and runs each raw sample through ``FTProcessor``; with no orientation, a stale one,
an invalid sample (NaN, inf, stale) or a saturated one it yields nothing, so consumers see a missing
wrench, never a zero force (a saturated sample is not fed to the processor either: the filter
restarts after it). Invalid and saturated samples are counted; a stream that delivers no new
sample, or no usable one, for ``stream_timeout_s`` is a fault (:meth:`FTDriverCore.stream_fault`).
Node (:class:`FTDriverNode`): reads the F/T device every period, publishes ``/ft/wrench`` in frame
``ft_sensor``, serves ``/ft_driver/tare`` (std_srvs/Trigger); a stream fault is ``/diagnostics`` ERROR.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np
from geometry_msgs.msg import WrenchStamped

from facet0_ros.config.ft_driver import FTDriverConfig
from facet0_ros.drivers.ft_processing import FTProcessor, ProcessedWrench
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.devices.interfaces import FTSensorDevice, WrenchSample
from facet0_sim.robot import FT_SITE, ArmKinematics
from msg_schemas.params import schema_of

NODE_NAME = "ft_driver"
JOINT_STATES = "/joint_states"
WRENCH = "/ft/wrench"
TARE_SERVICE = "/ft_driver/tare"



SCHEMA = schema_of(NODE_NAME, FTDriverConfig)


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
    msg.header.frame_id = topics.topic_spec(WRENCH).frame
    f, t = msg.wrench.force, msg.wrench.torque
    f.x, f.y, f.z, t.x, t.y, t.z = result.wrench.tolist()
    return msg


class FTDriverNode(DriverNode):
    """The F/T driver as a lifecycle node.

    Args:
        sensor: the F/T sensor device.
        kinematics: the arm's Pinocchio model (built from the robot MJCF when None).
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(
        self,
        sensor: FTSensorDevice,
        kinematics: ArmKinematics | None = None,
        *,
        context: Any = None,
        parameter_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self._sensor = sensor
        self._kinematics = kinematics or ArmKinematics.from_mjcf()
        self.core: FTDriverCore | None = None
        super().__init__(NODE_NAME, SCHEMA, FTDriverConfig, "sample_rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _sample_device(self) -> Any:
        return self._sensor

    def _configure(self, config: FTDriverConfig) -> None:
        self.core = FTDriverCore(config, self._kinematics)
        self._wrench = topics.create_publisher(self, WRENCH)
        self._joint_states = topics.create_subscription(self, JOINT_STATES, self._on_joint_states)
        self._tare = topics.create_service(self, TARE_SERVICE, self._on_tare)

    def on_activate(self, state: Any) -> Any:
        if self.config.tare_on_activate and self.core is not None:
            self.core.request_tare()
        return super().on_activate(state)

    def _on_config_change(self, config: FTDriverConfig) -> None:
        if self.core is not None:
            self.core.config = config

    def _monitored_inputs(self, config: FTDriverConfig) -> Mapping[str, float]:
        return {JOINT_STATES: config.joint_state_timeout_s}

    def _diagnostic_values(self) -> Mapping[str, Any]:
        core = self.core
        if core is None:
            return {}
        return {"tared": core.tared, "taring": core.processor.taring, "invalid_samples": core.invalid_samples,
                "saturated_samples": core.saturated_samples, "missing_orientation": core.missing_orientation}

    def _diagnostic_fault(self) -> str:
        if self._fault or self.core is None or not self.active:
            return self._fault
        return self.core.stream_fault(now_seconds(self))

    def _on_joint_states(self, msg: Any) -> None:
        now_s = now_seconds(self)
        self.core.update_joint_positions(msg.position, now_s)
        self.monitor.input_received(JOINT_STATES, now_s)

    def _on_tare(self, request: Any, response: Any) -> Any:
        if not self.active:
            response.success, response.message = False, "ft_driver is not active"
            return response
        self.core.request_tare()
        response.success = True
        response.message = f"tare started: averaging the next {self.config.tare_samples} samples"
        return response

    def _step(self, now_s: float) -> None:
        result = self.core.step(self._sensor.read(), now_s)
        if result is not None:
            self._publish(result)

    def _publish(self, result: ProcessedWrench) -> None:
        self._wrench.publish(wrench_msg(result, stamp_msg(self, self.config.stamp_source, result.stamp)))

    def _safe_stop(self) -> None:
        if self.core is not None:
            self.core.processor.reset()

    def _cleanup(self) -> None:
        self.destroy_service(self._tare)
        self.destroy_subscription(self._joint_states)
        self.destroy_lifecycle_publisher(self._wrench)
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``ft_driver --ros-args --params-file params/ft_driver.yaml``: attach the cell's F/T sensor and spin."""
    return run_node(SCHEMA, lambda devices: FTDriverNode(devices.ft_sensor), args, needs_devices=True)
