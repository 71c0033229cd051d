"""The sim side of ``/sim/expert_view``: a fixture's privileged read-outs as a :class:`~msg_schemas.wire.ExpertView`,
and a view joined with what a policy node measures itself into the scripted expert's observation.

Not light (reads ``mujoco.MjData`` through the fixture, builds ``facet0_sim.expert.ExpertObservation``);
the message codec itself is :mod:`msg_schemas.wire.expert`.
"""
from __future__ import annotations

import math
from typing import Any

from facet0_sim.expert import ExpertObservation
from msg_schemas.wire.expert import ExpertView, Pose


def view_of_fixture(fixture: Any, data: Any, stamp_s: float) -> ExpertView:
    """The view from a fixture's privileged read-outs of ``data`` (a ``mujoco.MjData``) at ``stamp_s`` s of sim time."""
    return ExpertView(
        stamp_s=float(stamp_s),
        part_pose=fixture.part_pose(data),
        part_held=bool(fixture.part_held(data)),
        part_goal_pose=fixture.part_goal_pose(data),
        slot_frame=fixture.slot_frame(data),
        press_points=tuple(fixture.press_points(data)),
        latches_clicked=tuple(bool(c) for c in fixture.latches_clicked(data)),
    )


def expert_observation(view: ExpertView, subgoal_index: int, tcp_pose: Pose, now: float,
                       gripper_opening: float = math.nan) -> ExpertObservation:
    """The expert's observation from a view plus what the policy node knows itself.

    Args:
        view: the decoded ``/sim/expert_view``.
        subgoal_index: the sub-goal in force (from ``/task/subgoal``).
        tcp_pose: the measured TCP pose (from ``/arm/ee_pose``).
        now: s, the observation time.
        gripper_opening: the measured opening [0 closed, 1 open] (from ``/gripper/state``); NaN
            marks it not yet filled in (a caller completing the view later with ``dataclasses.replace``).
    """
    return ExpertObservation(
        time=float(now), subgoal_index=int(subgoal_index), tcp_pose=tcp_pose, gripper_opening=float(gripper_opening),
        part_pose=view.part_pose, part_held=view.part_held, part_goal_pose=view.part_goal_pose,
        slot_frame=view.slot_frame, press_points=view.press_points, latches_clicked=view.latches_clicked,
    )
