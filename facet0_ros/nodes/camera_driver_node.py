"""camera_driver: the three RGB views as sensor_msgs/Image (rgb8) and CameraInfo at 15 Hz.

Core (:class:`CameraDriverCore`, no rclpy): checks each frame set (every view present, (H, W, 3)
uint8), skips a frame set the device has already delivered, and holds each view's pinhole model.
Node (:class:`CameraDriverNode`): reads the camera device every period and publishes
``/camera/<view>/image_raw`` and ``/camera/<view>/camera_info`` in the contract's optical frames.
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from facet0_ros.config.camera_driver import CameraDriverConfig
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.lifecycle import (
    DriverNode,
    run_node,
    stamp_msg,
)
from facet0_sim.cameras import intrinsics_from_fovy
from facet0_sim.devices.interfaces import CameraDevice, FrameSet
from msg_schemas.params import schema_of
from msg_schemas.wire.camera import image_topic, info_topic

NODE_NAME = "camera_driver"



SCHEMA = schema_of(NODE_NAME, CameraDriverConfig)


class CameraDriverCore:
    """Frame-set checks and per-view pinhole models, without ROS.

    Args:
        views: the view names the device delivers.
        intrinsics: view -> (3, 3) K for width x height; views missing here use ``fallback``.
        fallback: (width, height) -> (3, 3) K for a view without intrinsics.
    """

    def __init__(
        self,
        views: Sequence[str],
        intrinsics: Mapping[str, np.ndarray],
        fallback: Callable[[int, int], np.ndarray],
    ) -> None:
        self.views = tuple(views)
        self._intrinsics = {v: np.asarray(k, dtype=np.float64) for v, k in intrinsics.items()}
        self._fallback = fallback
        self._last_stamp = -math.inf
        self.repeated_frames = 0

    def intrinsics(self, view: str, width: int, height: int) -> np.ndarray:
        """(3, 3) K of ``view`` for a width x height image."""
        if view not in self._intrinsics:
            self._intrinsics[view] = self._fallback(width, height)
        return self._intrinsics[view]

    def step(self, frames: FrameSet) -> FrameSet | None:
        """The frame set if it is new and well-formed; None if the device repeated the last one.

        Raises:
            ValueError: a view is missing or an image is not (H, W, 3) uint8.
        """
        if frames.stamp == self._last_stamp:
            self.repeated_frames += 1
            return None
        for view in self.views:
            if view not in frames.images:
                raise ValueError(f"frame set at {frames.stamp} s lacks view {view!r}; has {sorted(frames.images)}")
            image = frames.images[view]
            if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                raise ValueError(f"view {view!r}: image {image.dtype} {image.shape}, expected (H, W, 3) uint8")
        self._last_stamp = frames.stamp
        return frames


def device_intrinsics(cameras: CameraDevice, views: Sequence[str]) -> Mapping[str, np.ndarray]:
    """view -> (3, 3) K from the device's ``intrinsics(view)``, or {} for a device that reports none."""
    reader = getattr(cameras, "intrinsics", None)
    return {view: reader(view) for view in views} if callable(reader) else {}


def image_msg(image: np.ndarray, stamp: Any, frame_id: str) -> Any:
    """A (H, W, 3) uint8 RGB image as sensor_msgs/Image, rgb8."""
    height, width, _ = image.shape
    msg = Image(height=height, width=width, encoding="rgb8", is_bigendian=0, step=3 * width,
                data=np.ascontiguousarray(image).tobytes())
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    return msg


def camera_info_msg(intrinsics: np.ndarray, width: int, height: int, stamp: Any, frame_id: str) -> Any:
    """sensor_msgs/CameraInfo of an undistorted pinhole camera with K = ``intrinsics`` (3, 3)."""
    projection = np.hstack([intrinsics, np.zeros((3, 1))])
    msg = CameraInfo(height=height, width=width, distortion_model="plumb_bob", d=[0.0] * 5,
                     k=intrinsics.reshape(-1).tolist(), r=np.eye(3).reshape(-1).tolist(),
                     p=projection.reshape(-1).tolist())
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    return msg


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
