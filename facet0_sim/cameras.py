"""Offscreen RGB rendering of the cell's camera views (headless: MUJOCO_GL=egl) and their intrinsics.

Shadows, reflections, skybox, fog and haze are switched off: under software GL they cost 30-40 ms
per view, while the views stay informative through the cell's lights (no shadow casting) and the
colour contrast of parts against the chassis.
"""
from __future__ import annotations

import math

import mujoco
import numpy as np

from facet0_sim.devices.interfaces import FrameSet

_COSTLY_RENDER_FLAGS = (
    mujoco.mjtRndFlag.mjRND_SHADOW,
    mujoco.mjtRndFlag.mjRND_REFLECTION,
    mujoco.mjtRndFlag.mjRND_SKYBOX,
    mujoco.mjtRndFlag.mjRND_FOG,
    mujoco.mjtRndFlag.mjRND_HAZE,
)


def intrinsics_from_fovy(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """(3, 3) pinhole K of a MuJoCo camera (vertical field of view fovy_deg, square pixels).

    Pixel coordinates follow ROS/OpenCV: the centre of pixel (u, v) is at (u, v), so the principal
    point of the symmetric MuJoCo frustum is ((width - 1) / 2, (height - 1) / 2).
    """
    focal = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array([[focal, 0.0, (width - 1) / 2.0],
                     [0.0, focal, (height - 1) / 2.0],
                     [0.0, 0.0, 1.0]])


class CameraRig:
    """Renders named cameras of one model to uint8 RGB images with one offscreen GL context.

    Args:
        model: the compiled cell model (its offscreen buffer must be at least width x height).
        camera_names: the views, in FrameSet order.
        width, height: image size, px.
    """

    def __init__(self, model: mujoco.MjModel, camera_names: tuple[str, ...], width: int, height: int) -> None:
        self.camera_names = camera_names
        self.width, self.height = width, height
        self._camera_ids = {name: _camera_id(model, name) for name in camera_names}
        self._intrinsics = {name: intrinsics_from_fovy(float(model.cam_fovy[cid]), width, height)
                            for name, cid in self._camera_ids.items()}
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        for flag in _COSTLY_RENDER_FLAGS:
            self._renderer.scene.flags[flag] = False

    def intrinsics(self, name: str) -> np.ndarray:
        """(3, 3) K of view `name` at this rig's width x height."""
        return self._intrinsics[name].copy()

    def render(self, data: mujoco.MjData) -> FrameSet:
        """All views of data's current state (positions must be forwarded), stamped data.time."""
        images = {}
        for name, camera_id in self._camera_ids.items():
            self._renderer.update_scene(data, camera=camera_id)
            images[name] = self._renderer.render()
        return FrameSet(stamp=float(data.time), images=images)

    def close(self) -> None:
        """Release the GL context."""
        self._renderer.close()


def _camera_id(model: mujoco.MjModel, name: str) -> int:
    camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if camera_id < 0:
        raise KeyError(f"no camera {name!r} in the model")
    return camera_id
