"""The local actor in the real refinement node: the node subscribes the views its backend declares, so the actor,
which encodes the coarse model's three views, refines instead of holding."""
from __future__ import annotations

import numpy as np
import pytest
from policy_helpers import SIM_TIME, PolicyInputs
from tiny_policy import IMAGE_SIZE, tiny_adapted_actor

from facet0_ros.cores.refinement_expert import REFINEMENT_VIEW, refinement_views
from facet0_ros.nodes.refinement_expert_node import RefinementExpertNode
from msg_schemas.wire import decode_chunk


@pytest.fixture(scope="module")
def adapted(tmp_path_factory):
    return tiny_adapted_actor(tmp_path_factory.mktemp("local_actor"))


def test_the_refinement_node_feeds_the_local_actor_every_view_it_encodes(ros, adapted) -> None:
    node = ros.add(RefinementExpertNode(context=ros.context, parameter_overrides={
        **SIM_TIME, "backend": "local-actor", "checkpoint": str(adapted)}))
    assert refinement_views(node.backend_entry) == ("wrist", "scene_left", "scene_right")
    refined = ros.collect("/policy/refined_chunk")
    inputs = PolicyInputs(ros, image_size=(IMAGE_SIZE, IMAGE_SIZE))
    inputs.wait_for(1, privileged=False)
    inputs.set_subgoal(2)  # align: contact-critical, the refinement slot is active
    inputs.advance(0.2)
    coarse = np.tile(np.array([0.4, 0.0, 0.2, np.pi, 0.0, 0.0, 1.0, 0, 0, -2.0, 0, 0, 0]), (50, 1))
    inputs.feed_coarse(coarse)
    assert refined and node.last_decision.mode == "refine", node.last_decision
    chunk = decode_chunk(refined[-1])
    assert (chunk == chunk[0]).all() and np.allclose(chunk[0, 3:6], coarse[0, 3:6])
    assert refinement_views(None) == (REFINEMENT_VIEW,)  # any other backend: the wrist view alone
