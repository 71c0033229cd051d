"""camera_driver's core (no rclpy): frames, intrinsics, Image and CameraInfo."""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from sensor_msgs.msg import CameraInfo, Image

from facet0_sim.devices.interfaces import CameraDevice, FrameSet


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
