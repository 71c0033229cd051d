"""Topic-tool tests use the project's ROS harness (tests/ros/conftest.py): own context, domain id, transport."""
from __future__ import annotations

import importlib.util
from pathlib import Path

_HARNESS_PATH = Path(__file__).resolve().parents[1] / "ros" / "conftest.py"
_spec = importlib.util.spec_from_file_location("facet0_tests_ros_harness", _HARNESS_PATH)
_harness = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_harness)

ros = _harness.ros
ros_environment = _harness.ros_environment
RosHarness = _harness.RosHarness
