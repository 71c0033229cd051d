"""The GL back-end of the cell's offscreen rendering, chosen before anything imports mujoco.

mujoco reads ``MUJOCO_GL`` once, on import, and takes unset and empty alike as "glfw", which needs a display; a
cell renders its cameras headless (EGL) unless the user named another back-end.
"""
from __future__ import annotations

import os
from typing import MutableMapping

HEADLESS_GL = "egl"


def use_headless_gl(environ: MutableMapping[str, str] | None = None) -> str:
    """Set ``MUJOCO_GL`` to EGL in ``environ`` (``os.environ`` by default) when it is unset or blank; the value."""
    environ = os.environ if environ is None else environ
    if not environ.get("MUJOCO_GL", "").strip():
        environ["MUJOCO_GL"] = HEADLESS_GL
    return environ["MUJOCO_GL"]
