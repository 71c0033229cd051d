"""arm_driver parameters: the proprioception driver's rate, command timeout and device attachment."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from msg_schemas.params import check_config, param


@dataclass(frozen=True)
class ArmDriverConfig:
    """arm_driver settings."""

    rate_hz: float = param(200.0, "the expected sample rate; the loop rate when sample_trigger is timer",
                           unit="Hz", range=(200.0, 1000.0))
    command_timeout_s: float = param(0.05, "an effort command older than this is stale: the driver then commands "
                                           "zero torque and the arm holds under its own gravity compensation",
                                     unit="s", range=(0.002, 1.0), live=True)
    stamp_source: str = common.stamp_source()
    sample_trigger: str = common.sample_trigger()
    autostart: bool = common.autostart()
    device_backend: str = common.device_backend()
    device_segment: str = common.device_segment()
    device_attach_timeout_s: float = common.device_attach_timeout()
    realtime_priority: int = common.realtime_priority(70)

    def __post_init__(self) -> None:
        check_config(self)
        if self.command_timeout_s * self.rate_hz < 1.0:
            raise ValueError(
                f"ArmDriverConfig.command_timeout_s = {self.command_timeout_s} s is shorter than one "
                f"period at rate_hz = {self.rate_hz} Hz; allowed >= {1.0 / self.rate_hz:.4f} s"
            )
