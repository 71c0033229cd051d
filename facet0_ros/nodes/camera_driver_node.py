"""camera_driver: the three RGB views as sensor_msgs/Image (rgb8) and CameraInfo at 15 Hz.

Core (:class:`CameraDriverCore`, no rclpy): checks each frame set (every view present, (H, W, 3)
uint8), skips a frame set the device has already delivered, and holds each view's pinhole model.
Node (:class:`CameraDriverNode`): reads the camera device every period and publishes
``/camera/<view>/image_raw`` and ``/camera/<view>/camera_info`` in the contract's optical frames.
"""
from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from facet0_ros.config.camera_driver import CameraDriverConfig
from facet0_ros.cores.camera_driver import CameraDriverCore, camera_info_msg, device_intrinsics, image_msg
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.cameras import intrinsics_from_fovy
from facet0_sim.devices.interfaces import CameraDevice
from msg_schemas.params import schema_of
from msg_schemas.wire.camera import image_topic, info_topic

NODE_NAME = "camera_driver"


SCHEMA = schema_of(NODE_NAME, CameraDriverConfig)


class CameraDriverNode(DriverNode):
    """The camera driver as a lifecycle node.

    Args:
        cameras: the camera device.
        intrinsics: view -> (3, 3) K; by default the device's ``intrinsics(view)`` where it has one,
            else a pinhole model from the ``fovy_deg`` parameter.
        context: the rclpy context (default: the global one).
        parameter_overrides: parameter values (checked against SCHEMA).
    """

    def __init__(
        self,
        cameras: CameraDevice,
        intrinsics: Mapping[str, np.ndarray] | None = None,
        *,
        context: Any = None,
        parameter_overrides: Mapping[str, Any] | None = None,
    ) -> None:
        self._cameras = cameras
        self._given_intrinsics = intrinsics
        self.core: CameraDriverCore | None = None
        super().__init__(NODE_NAME, SCHEMA, CameraDriverConfig, "rate_hz",
                         context=context, parameter_overrides=parameter_overrides)

    def _device_intrinsics(self, views: Sequence[str]) -> Mapping[str, np.ndarray]:
        if self._given_intrinsics is not None:
            return self._given_intrinsics
        return device_intrinsics(self._cameras, views)

    def _sample_device(self) -> Any:
        return self._cameras

    def _configure(self, config: CameraDriverConfig) -> None:
        views = self._cameras.view_names()
        self.core = CameraDriverCore(
            views, self._device_intrinsics(views),
            lambda width, height: intrinsics_from_fovy(self.config.fovy_deg, width, height),
        )
        # KeyError (naming the contract) if the device has a view the contract does not list.
        self._outputs = {
            view: (topics.create_publisher(self, image_topic(view)), topics.create_publisher(self, info_topic(view)),
                   topics.topic_spec(image_topic(view)).frame)
            for view in views
        }

    def _step(self, now_s: float) -> None:
        frames = self.core.step(self._cameras.read_frames())
        if frames is None:
            return
        stamp = stamp_msg(self, self.config.stamp_source, frames.stamp)
        for view, (image_pub, info_pub, frame_id) in self._outputs.items():
            image = frames.images[view]
            height, width, _ = image.shape
            image_pub.publish(image_msg(image, stamp, frame_id))
            info_pub.publish(camera_info_msg(self.core.intrinsics(view, width, height), width, height,
                                             stamp, frame_id))

    def _diagnostic_values(self) -> Mapping[str, Any]:
        return {"repeated_frames": self.core.repeated_frames} if self.core else {}

    def _cleanup(self) -> None:
        for image_pub, info_pub, _ in self._outputs.values():
            self.destroy_lifecycle_publisher(image_pub)
            self.destroy_lifecycle_publisher(info_pub)
        self._outputs = {}
        self.core = None


def main(args: Sequence[str] | None = None) -> int:
    """``camera_driver --ros-args --params-file params/camera_driver.yaml``: attach the cell's cameras and spin."""
    return run_node(SCHEMA, lambda devices: CameraDriverNode(devices.cameras), args, needs_devices=True)
