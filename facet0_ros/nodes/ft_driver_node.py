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

from typing import Any, Mapping, Sequence

from facet0_ros.config.ft_driver import FTDriverConfig
from facet0_ros.cores.ft_driver import WRENCH, FTDriverCore, wrench_msg
from facet0_ros.drivers.ft_processing import ProcessedWrench
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.diagnostics import now_seconds
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.devices.interfaces import FTSensorDevice
from facet0_sim.robot import ArmKinematics
from msg_schemas.params import schema_of

NODE_NAME = "ft_driver"
JOINT_STATES = "/joint_states"
TARE_SERVICE = "/ft_driver/tare"


SCHEMA = schema_of(NODE_NAME, FTDriverConfig)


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
