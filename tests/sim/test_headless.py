"""The GL back-end chosen for the cameras before mujoco is imported."""
from __future__ import annotations

import pytest

from facet0_sim.headless import HEADLESS_GL, use_headless_gl


@pytest.mark.parametrize("environ", [{}, {"MUJOCO_GL": ""}, {"MUJOCO_GL": "  "}], ids=["unset", "empty", "blank"])
def test_unset_or_blank_renders_headless(environ: dict[str, str]) -> None:
    # mujoco takes an empty MUJOCO_GL as GLFW, which needs a display: the camera driver then faults.
    assert use_headless_gl(environ) == HEADLESS_GL
    assert environ["MUJOCO_GL"] == HEADLESS_GL


def test_a_named_backend_is_kept() -> None:
    environ = {"MUJOCO_GL": "osmesa"}
    assert use_headless_gl(environ) == "osmesa"
    assert environ == {"MUJOCO_GL": "osmesa"}
