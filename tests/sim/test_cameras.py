"""The three camera views: shapes, informative content, response to a moved part, intrinsics."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from sim_helpers import PEG_HALF_SIZE, PegFixture

from facet0_sim.cameras import intrinsics_from_fovy
from facet0_sim.cell import CAMERA_NAMES, Cell, CellConfig


@pytest.fixture(scope="module")
def cell() -> Cell:
    cell = Cell(CellConfig(), PegFixture())
    yield cell
    cell.close()


def _move_peg(cell: Cell, offset: np.ndarray) -> None:
    start = cell.fixture.peg_qpos
    cell.data.qpos[start:start + 3] += offset
    mujoco.mj_forward(cell.model, cell.data)


def _project(cell: Cell, name: str, point: np.ndarray) -> tuple[int, int]:
    """Pixel (u column, v row) of a world point (3,) m in view `name`."""
    origin, rotation = cell.camera_optical_pose(name)
    x, y, z = rotation.T @ (point - origin)
    k = cell.camera_intrinsics(name)
    return round(k[0, 0] * x / z + k[0, 2]), round(k[1, 1] * y / z + k[1, 2])


def test_three_views_of_the_configured_size(cell: Cell) -> None:
    cell.reset(0)
    frames = cell.render_frames()
    assert tuple(frames.images) == CAMERA_NAMES == cell.camera_names()
    assert frames.stamp == cell.time
    for image in frames.images.values():
        assert image.shape == (96, 96, 3) and image.dtype == np.uint8


def test_views_are_informative_and_distinct(cell: Cell) -> None:
    cell.reset(0)
    images = [image.astype(float) for image in cell.render_frames().images.values()]
    for image in images:
        assert image.std() > 20.0  # structure, not a blank frame
        assert 20.0 < image.mean() < 235.0  # neither black nor blown out
    for i in range(len(images)):
        for j in range(i + 1, len(images)):
            assert np.abs(images[i] - images[j]).mean() > 10.0


def test_a_part_moved_in_view_changes_the_image(cell: Cell) -> None:
    cell.reset(0)
    before = cell.render_frames().images
    _move_peg(cell, np.array([0.0, 0.06, 0.0]))
    after = cell.render_frames().images
    for name in ("scene_left", "scene_right"):
        changed = np.any(before[name] != after[name], axis=2)
        assert 10 < changed.sum() < 0.2 * changed.size  # the peg moved, the scene did not
    _move_peg(cell, np.array([0.0, -0.06, 0.0]))
    np.testing.assert_array_equal(cell.render_frames().images["scene_left"], before["scene_left"])


def test_intrinsics_project_the_part_onto_its_pixels(cell: Cell) -> None:
    """K and the optical frame put the peg's top face centre on red (peg-coloured) pixels."""
    cell.reset(0)
    images = cell.render_frames().images
    peg_top = cell.body_pose("peg")[0] + [0.0, 0.0, PEG_HALF_SIZE[2]]
    for name in ("scene_left", "scene_right"):
        u, v = _project(cell, name, peg_top)
        assert 0 <= u < 96 and 0 <= v < 96
        red, green, blue = images[name][v, u].astype(int)
        assert red > 2 * green and red > 2 * blue, f"{name} pixel ({u}, {v}) = {images[name][v, u]}"


def test_intrinsics_follow_fovy_and_size() -> None:
    k = intrinsics_from_fovy(90.0, 64, 48)
    assert k[0, 0] == pytest.approx(24.0) and k[1, 1] == pytest.approx(24.0)
    assert (k[0, 2], k[1, 2]) == (31.5, 23.5)
    small = Cell(CellConfig(camera_width=64, camera_height=48))
    try:
        frames = small.render_frames()
        assert all(image.shape == (48, 64, 3) for image in frames.images.values())
        np.testing.assert_allclose(small.camera_intrinsics("wrist"),
                                   intrinsics_from_fovy(float(small.model.camera("wrist").fovy[0]), 64, 48))
        with pytest.raises(KeyError, match="unknown camera"):
            small.camera_intrinsics("top")
    finally:
        small.close()
