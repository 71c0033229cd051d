"""The learned backends in the real policy nodes: chunks from a tiny checkpoint trained here in seconds, the model
loaded and warmed up at start-up, and a checkpoint the cell cannot use refused at start-up naming the field."""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from policy_helpers import SIM_TIME, PolicyInputs
from tiny_policy import IMAGE_SIZE, tiny_dataset, train_tiny

from facet0_policy.checkpoint import CheckpointError
from facet0_policy.flow_backend import warm_up
from facet0_policy.interface import BackendConfig, make_backend
from facet0_ros.nodes.coarse_policy_node import CoarsePolicyNode
from facet0_ros.nodes.refinement_expert_node import RefinementExpertNode
from facet0_ros.observation import stamp_seconds
from msg_schemas.wire import decode_chunk


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    root = tmp_path_factory.mktemp("learned")
    dataset = tiny_dataset(root)
    return {kind: train_tiny(dataset, root / kind, kind, steps=5) for kind in ("coarse", "refinement")}


def _inputs(ros, node_count: int = 1) -> PolicyInputs:
    inputs = PolicyInputs(ros, image_size=(IMAGE_SIZE, IMAGE_SIZE))
    inputs.wait_for(node_count, privileged=False)
    return inputs


def test_the_coarse_node_publishes_valid_chunks_from_a_flow_checkpoint(ros, checkpoints) -> None:
    overrides = {**SIM_TIME, "backend": "flow", "checkpoint": str(checkpoints["coarse"])}
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides=overrides))
    assert node.active and node.backend.calls == 0  # loaded and warmed up at start-up, no decision yet
    chunks = ros.collect("/policy/coarse_chunk")
    inputs = _inputs(ros)
    inputs.set_subgoal(0)
    inputs.advance(1.0)
    assert len(chunks) >= 8 and node.holds <= 2, (len(chunks), node.holds)
    for msg in chunks:
        chunk = decode_chunk(msg)
        assert chunk.shape == (50, 13) and np.all(np.isfinite(chunk))
        assert np.allclose(np.linalg.norm(chunk[:, 3:6], axis=1) <= np.pi + 1e-6, True)  # a rotation vector
        assert 0.0 <= stamp_seconds(msg.header.stamp) <= inputs.now
    latency = node.backend.latency_us()
    assert latency["p50"] > 0 and node.backend.calls >= len(chunks)


def test_the_refinement_node_refines_near_contact_with_a_flow_refine_checkpoint(ros, checkpoints) -> None:
    overrides = {**SIM_TIME, "backend": "flow-refine", "checkpoint": str(checkpoints["refinement"])}
    node = ros.add(RefinementExpertNode(context=ros.context, parameter_overrides=overrides))
    refined = ros.collect("/policy/refined_chunk")
    inputs = _inputs(ros)
    inputs.set_subgoal(2)  # align: contact-critical
    inputs.advance(0.2)
    coarse = np.tile(np.array([0.4, 0.0, 0.2, np.pi, 0.0, 0.0, 1.0, 0, 0, -2.0, 0, 0, 0]), (50, 1))
    inputs.feed_coarse(coarse)
    assert refined and node.last_decision.mode == "refine", node.last_decision
    for msg in refined:
        chunk = decode_chunk(msg)
        assert chunk.shape == (50, 13) and np.all(np.isfinite(chunk))


def test_a_checkpoint_of_another_layout_or_kind_is_refused_at_start_up(ros, checkpoints, tmp_path) -> None:
    other = tmp_path / "other_horizon"
    shutil.copytree(checkpoints["coarse"], other)
    meta = json.loads((other / "checkpoint.json").read_text())
    meta["model_config"]["horizon"] = 40
    (other / "checkpoint.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointError, match="horizon"):
        CoarsePolicyNode(context=ros.context, parameter_overrides={**SIM_TIME, "backend": "flow",
                                                                    "checkpoint": str(other)})
    with pytest.raises(CheckpointError, match="kind"):
        make_backend("flow", BackendConfig(checkpoint=str(checkpoints["refinement"])))
    with pytest.raises(ValueError, match="needs a checkpoint"):
        make_backend("flow-refine", BackendConfig())


def test_a_seeded_trial_replays_and_an_ablation_predicts_no_wrench(checkpoints, tmp_path) -> None:
    backend = make_backend("flow", BackendConfig(checkpoint=str(checkpoints["coarse"])))
    ablation = make_backend("flow", BackendConfig(checkpoint=str(train_tiny(
        tiny_dataset(tmp_path), tmp_path / "ablation", "coarse", steps=2, variant="wrench_input"))))
    observations = []
    original = backend.infer
    backend.infer = lambda o: observations.append(o) or original(o)
    warm_up(backend)
    first = original(observations[0])
    backend.reset()
    assert np.array_equal(first, original(observations[0]))
    assert np.all(ablation.infer(observations[0])[:, 7:] == 0.0)
