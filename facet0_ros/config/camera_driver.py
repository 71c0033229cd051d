"""camera_driver parameters: the frame-set rate and the fallback pinhole model."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from msg_schemas.params import check_config, param


@dataclass(frozen=True)
class CameraDriverConfig:
    """camera_driver settings."""

    rate_hz: float = param(15.0, "frame-set read and publish rate (the data timeline is 15 Hz)",
                           unit="Hz", range=(1.0, 60.0))
    fovy_deg: float = param(45.0, "vertical field of view of the pinhole model used for a view whose device "
                                  "reports no intrinsics", unit="deg", range=(1.0, 179.0))
    stamp_source: str = common.stamp_source()
    sample_trigger: str = common.sample_trigger()
    autostart: bool = common.autostart()
    device_backend: str = common.device_backend()
    device_segment: str = common.device_segment()
    device_attach_timeout_s: float = common.device_attach_timeout()

    def __post_init__(self) -> None:
        check_config(self)
