"""camera_driver: frame checks in the core; the node on a real Cell publishes the contract's images and CameraInfo."""
from __future__ import annotations

import numpy as np
import pytest

from facet0_ros.cores.camera_driver import CameraDriverCore
from facet0_ros.nodes.camera_driver_node import CameraDriverNode
from facet0_sim.cameras import intrinsics_from_fovy
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.devices.interfaces import FrameSet
from msg_schemas.contract import load_contract

VIEWS = ("scene_left", "scene_right", "wrist")


def frames(stamp: float, **override) -> FrameSet:
    images = {v: np.zeros((4, 6, 3), np.uint8) for v in VIEWS}
    images.update(override)
    return FrameSet(stamp, images)


def test_core_checks_frames_and_skips_repeats() -> None:
    core = CameraDriverCore(VIEWS, {}, lambda w, h: intrinsics_from_fovy(45.0, w, h))
    assert core.step(frames(0.1)) is not None
    assert core.step(frames(0.1)) is None and core.repeated_frames == 1
    with pytest.raises(ValueError, match="expected \\(H, W, 3\\) uint8"):
        core.step(frames(0.2, wrist=np.zeros((4, 6, 3), np.float32)))
    with pytest.raises(ValueError, match="lacks view 'scene_right'"):
        core.step(FrameSet(0.3, {"scene_left": np.zeros((4, 6, 3), np.uint8)}))
    assert core.intrinsics("wrist", 6, 4)[0, 2] == pytest.approx(2.5)


def test_publishes_three_rgb8_views_with_the_cells_intrinsics(ros, cell, run_cell) -> None:
    cameras = in_process_devices(cell).cameras
    intrinsics = {view: cell.camera_intrinsics(view) for view in VIEWS}
    ros.add(CameraDriverNode(cameras, intrinsics, context=ros.context))
    contract = load_contract()
    images = {v: ros.collect(f"/camera/{v}/image_raw") for v in VIEWS}
    infos = {v: ros.collect(f"/camera/{v}/camera_info") for v in VIEWS}
    assert run_cell(ros, cell, 3.0, until=lambda: all(images.values()) and all(infos.values()))
    truth = cameras.read_frames()
    for view in VIEWS:
        image, info = images[view][-1], infos[view][-1]
        frame = contract.topic(f"/camera/{view}/image_raw").frame
        assert image.encoding == "rgb8" and image.header.frame_id == info.header.frame_id == frame
        pixels = np.frombuffer(bytes(image.data), np.uint8).reshape(image.height, image.width, 3)
        assert pixels.shape == truth.images[view].shape and image.step == 3 * image.width
        assert pixels.std() > 1.0  # a rendered scene, not a blank buffer
        assert np.allclose(np.array(info.k).reshape(3, 3), intrinsics[view])
        assert np.allclose(np.array(info.p).reshape(3, 4)[:, :3], intrinsics[view])
        assert image.header.stamp == info.header.stamp
