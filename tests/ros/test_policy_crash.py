"""A policy node crashes mid-trial: the safety operator runs out the held chunk, then the arm holds its last target."""
from __future__ import annotations

import numpy as np
import pytest
from lockstep_helpers import probe, start_trial

from facet0_ros.lockstep import LockstepCell, LockstepConfig
from facet0_ros.observation import stamp_seconds
from facet0_ros.plumbing import topics
from msg_schemas.wire import decode_target

ROW_PERIOD_S = 1.0 / 15.0
HORIZON = 50


def crash(cell: LockstepCell, name: str) -> None:
    """What a dead policy process leaves behind in the graph: nothing of that node runs any more."""
    node = cell.nodes.pop(name)
    cell.executor.remove_node(node)
    node.destroy_node()


@pytest.mark.slow
def test_after_a_policy_crash_the_held_chunk_runs_out_and_the_arm_holds_its_last_safe_target() -> None:
    holder: dict = {}
    with LockstepCell(LockstepConfig(task="ram", trial_timeout_s=30.0), extra_nodes=(probe(holder),)) as cell:
        node = holder["node"]
        chunks, targets, poses = [], [], []
        topics.create_subscription(node, "/policy/refined_chunk",
                                   lambda m: chunks.append(stamp_seconds(m.header.stamp)))
        topics.create_subscription(node, "/safety/target",
                                   lambda m: targets.append((cell.time_s, decode_target(m))))
        topics.create_subscription(node, "/arm/ee_pose", lambda m: poses.append(
            (cell.time_s, np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]))))
        start_trial(cell, node)
        cell.run_for(3.0)  # the arm is on its way to the part
        assert chunks, "no chunk before the crash"
        crash(cell, "refinement_expert")
        crash(cell, "coarse_policy")
        crashed_at, last_chunk = cell.time_s, chunks[-1]
        cell.run_for(HORIZON * ROW_PERIOD_S + 2.0)

    assert chunks[-1] == last_chunk, "a chunk arrived after the crash"
    after = [(t, target) for t, target in targets if t > crashed_at]
    run_out = last_chunk + HORIZON * ROW_PERIOD_S  # the held chunk's last row is due before this
    # the safety operator steps the held chunk only while it has a row due, then publishes nothing
    assert after and max(t for t, _ in after) <= run_out + 0.06
    final_target = targets[-1][1]
    held = [(t, p) for t, p in poses if t > run_out + 0.5]
    assert held, "no pose after the held chunk ran out"
    drift = max(np.linalg.norm(p - held[0][1]) for _, p in held)
    assert drift < 1e-3  # the arm holds still on its last safe target, not wandering
    assert np.linalg.norm(held[-1][1] - final_target[:3]) < 5e-3
