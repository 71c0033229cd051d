"""``facet0 cell``: the plain-Python cell's commands, ``check`` (:mod:`cell_check`) and ``evaluate`` (:mod:`evaluate`).

:mod:`facet0_ros.commands.cell_check` owns the trial runner and the per-task summary; ``evaluate`` uses them.
"""
from __future__ import annotations

from typing import Any

from facet0_ros.commands import cell_check, evaluate


def add_parser(subparsers: Any) -> None:
    """Add the ``cell`` group, with ``check`` and ``evaluate``, to the ``facet0`` commands."""
    cell = subparsers.add_parser("cell", help="the simulated cell without ROS",
                                 description="The simulated cell in plain Python (no ROS).")
    commands = cell.add_subparsers(dest="cell_command", metavar="COMMAND", required=True)
    cell_check.add_parser(commands)
    evaluate.add_parser(commands)
