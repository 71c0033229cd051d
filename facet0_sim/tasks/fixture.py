"""The contract between the cell (``facet0_sim.cell``) and a task's fixture.

The cell owns the robot, the table, the feeder area and a mocap body ``chassis`` whose pose it
randomises per trial; a fixture supplies what sits on the chassis (slots, latches, levers), the
free part(s) it is about, the laws MuJoCo cannot express (latch detents), and the per-trial reset.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import mujoco
import numpy as np

from facet0_sim.tasks.spec import TaskSpec

# The cell's contact sensor (force, world axes, reduce="netforce") of the chassis subtree on the robot.
FIXTURE_ON_ROBOT_SENSOR = "fixture_on_robot"


@dataclass(frozen=True)
class FixtureMJCF:
    """MJCF fragments a fixture contributes; each is spliced into the cell's one model.

    Args:
        chassis: elements placed inside ``<body name="chassis" mocap="true">`` (chassis frame:
            origin at the chassis top surface centre, z up).
        worldbody: elements placed directly in ``<worldbody>`` (the free parts, with freejoints).
        sections: top-level sections by tag ("default", "asset", "equality", "contact", "sensor")
            -> inner XML.
        graspable_bodies: names of the bodies the gripper may hold (the cell creates a weld for each).
    """

    chassis: str
    worldbody: str = ""
    sections: dict[str, str] = field(default_factory=dict)
    graspable_bodies: tuple[str, ...] = ()


@runtime_checkable
class TaskFixture(Protocol):
    spec: TaskSpec

    def mjcf(self) -> FixtureMJCF: ...

    def bind(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up every id this fixture uses, once, after the cell compiled the model."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData, rng: np.random.Generator) -> None:
        """Place the part(s) at the feeder with noise and reset latches; chassis is already placed."""

    def apply_passive_forces(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Write fixture laws (latch detents) into ``data.qfrc_applied``; called before every mj_step."""
