"""Task and sub-goal definitions: the paper's task table as validated frozen dataclasses."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

VERBS = ("pick", "hold", "rotate", "align", "place", "push", "press")
CONTACT_CRITICAL_VERBS = frozenset({"align", "place", "push", "press"})
PHASES = ("approach", "align", "insert", "press", "seat", "fasten", "retreat")
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass(frozen=True)
class SubGoal:
    """One step of a task's chain, and the controller mode it runs under.

    Args:
        verb: one of VERBS.
        instruction: the sub-goal instruction, e.g. "press down the RAM until it locks into place".
        force_axes: task-frame axes (of AXES) that are force-regulated; the rest track position.
            This is the diagonal of the selection matrix S (1 = force).
        force_setpoint: (6,) N, N·m, the task-frame wrench regulated on ``force_axes`` (others ignored).
            Sign convention: the wrench the tool applies to the environment.
        f_max: N, the safety limit on the contact force magnitude during this sub-goal.
        task_frame: name of the cell site whose orientation defines the task frame ("world" for
            the robot base frame).
    """

    verb: str
    instruction: str
    force_axes: tuple[str, ...] = ()
    force_setpoint: tuple[float, ...] = (0.0,) * 6
    f_max: float = 70.0
    task_frame: str = "world"

    def __post_init__(self) -> None:
        if self.verb not in VERBS:
            raise ValueError(f"SubGoal.verb {self.verb!r} is not one of {VERBS}")
        bad = [a for a in self.force_axes if a not in AXES]
        if bad:
            raise ValueError(f"SubGoal.force_axes {bad} not in {AXES}")
        if len(self.force_setpoint) != 6 or not np.all(np.isfinite(self.force_setpoint)):
            raise ValueError(f"SubGoal.force_setpoint must be 6 finite numbers, got {self.force_setpoint}")
        if not 0.0 < self.f_max <= 500.0:
            raise ValueError(f"SubGoal.f_max {self.f_max} N out of range (0, 500]")

    @property
    def contact_critical(self) -> bool:
        return self.verb in CONTACT_CRITICAL_VERBS

    @property
    def selection(self) -> np.ndarray:
        """(6,) selection-matrix diagonal in the task frame: 1.0 force-regulated, 0.0 position-tracked."""
        return np.array([1.0 if a in self.force_axes else 0.0 for a in AXES])


@dataclass(frozen=True)
class TaskSpec:
    """One task of the suite.

    Args:
        name: registry name ("ram", "cpu", "disk", "gpu", "lever").
        instruction: the overall instruction, e.g. "pick up the RAM and install it".
        subgoals: the chain, in execution order.
        clearance_mm: tightest clearance among the critical sub-goals, mm.
        contact_character: one line from the paper's task table.
    """

    name: str
    instruction: str
    subgoals: tuple[SubGoal, ...]
    clearance_mm: float
    contact_character: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        if not self.subgoals:
            raise ValueError(f"TaskSpec {self.name!r} has no sub-goals")
        if not 0.01 <= self.clearance_mm <= 5.0:
            raise ValueError(f"TaskSpec.clearance_mm {self.clearance_mm} out of range [0.01, 5]")

    @property
    def f_max(self) -> float:
        return max(s.f_max for s in self.subgoals)


def free_subgoal(verb: str, instruction: str, f_max: float) -> SubGoal:
    """A free-space sub-goal (pick, hold, rotate): position control on every axis, world frame."""
    return SubGoal(verb=verb, instruction=instruction, f_max=f_max, task_frame="world")


def contact_subgoal(verb: str, instruction: str, f_max: float, task_frame: str, push: float) -> SubGoal:
    """A contact-critical sub-goal: force regulated along the insertion axis z (``push`` N into the
    slot), the other axes position-tracked (impedance: compliant enough for the chamfer to steer the
    part; 0 N force regulation laterally drifted under a residual F/T offset)."""
    return SubGoal(verb=verb, instruction=instruction, force_axes=("z",),
                   force_setpoint=(0.0, 0.0, push, 0.0, 0.0, 0.0), f_max=f_max, task_frame=task_frame)
