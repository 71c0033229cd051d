"""A policy emitting NaN, out-of-workspace or huge-step chunks into a running cell: nothing of it reaches the arm."""
from __future__ import annotations

import math

import numpy as np
import pytest
from lockstep_helpers import start_trial

from facet0_ros.config.cell import CellParams
from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from msg_schemas.wire import decode_target, encode_chunk

HORIZON = 50


def bad_policy(plan: list[str], holder: dict):
    """A node in place of the policy: every 50 ms of sim time a chunk of the next kind in ``plan``, around the
    measured pose."""

    def factory(context):
        node = sim_time_node("bad_policy", context)
        holder["node"] = node
        chunks = topics.create_publisher(node, "/policy/refined_chunk")
        latest: dict = {}
        topics.create_subscription(node, "/arm/ee_pose", lambda m: latest.__setitem__("pose", m))

        def publish() -> None:
            if "pose" not in latest or not plan:
                return
            kind = plan.pop(0)
            p = latest["pose"].pose.position
            chunk = np.zeros((HORIZON, 13))
            chunk[:, :3] = [p.x, p.y, p.z]
            chunk[:, 3:6] = [math.pi, 0.0, 0.0]
            chunk[:, 6] = 1.0
            if kind == "far":  # 2 m away, far outside the workspace box
                chunk[:, :3] += [2.0, 2.0, 2.0]
            elif kind == "jump":  # 20 cm in one decision, the per-step limit is 1 cm
                chunk[:, 2] += 0.2
            msg = to_msg(encode_chunk(chunk), node.get_clock().now().to_msg())
            if kind == "nan":
                for point in msg.points:
                    point.positions[0] = float("nan")
            chunks.publish(msg)

        node.create_timer(0.05, publish)
        return node

    return factory


@pytest.mark.slow
def test_nan_far_and_huge_step_chunks_never_reach_the_controller_and_events_say_why() -> None:
    plan = ["hold"] * 10 + ["nan"] * 10 + ["far"] * 20 + ["jump"] * 20 + ["hold"] * 10
    holder: dict = {}
    box = CellParams.load().safety_operator
    with LockstepCell(LockstepConfig(task="ram", policy_nodes=False, cameras=False),
                      extra_nodes=(bad_policy(plan, holder),)) as cell:
        node = holder["node"]
        targets, events, poses = [], [], []
        topics.create_subscription(node, "/safety/target", lambda m: targets.append(decode_target(m)))
        topics.create_subscription(node, "/safety/events", lambda m: events.extend(s.name for s in m.status))
        topics.create_subscription(node, "/arm/ee_pose", lambda m: poses.append(
            np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])))
        start_trial(cell, node)
        cell.run_for(4.0)
        assert not plan, "the bad policy did not get through its plan"

    targets = np.array(targets)
    poses = np.array(poses)
    assert len(targets) > 40 and np.all(np.isfinite(targets))
    low, high = np.array(box.workspace_min), np.array(box.workspace_max)
    assert np.all(targets[:, :3] >= low - 1e-9) and np.all(targets[:, :3] <= high + 1e-9)
    steps = np.linalg.norm(np.diff(targets[:, :3], axis=0), axis=1)
    assert steps.max() <= box.max_step_translation + 1e-9
    # the arm starts inside the box (home is 33 mm below its top), leaves it by no more than it overshoots a
    # target on the box's face (1.7 mm measured) and ends inside it
    outside = np.maximum(low - poses, 0.0).max(axis=1) + np.maximum(poses - high, 0.0).max(axis=1)
    assert outside[0] == 0.0 and outside.max() <= 3e-3 and outside[-1] < 1e-3
    # every kind of intervention is named
    assert {"rejected_chunk", "workspace_clip", "translation_limit"} <= set(events), sorted(set(events))
