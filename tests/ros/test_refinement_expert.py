"""refinement_expert: pass-through shifts the coarse chunk by the elapsed rows; contact-critical sub-goals are
refined."""

from __future__ import annotations

import numpy as np
import pytest
from policy_helpers import SIM_TIME, PolicyInputs, RamScene, latest_status, status_values

from facet0_policy.interface import VIEWS, BackendConfig, PolicyObservation, advance_chunk, data_ticks
from facet0_policy.passthrough import PassThroughBackend
from facet0_ros.cores.refinement_expert import RefinementCore, StampedChunk
from facet0_ros.nodes.refinement_expert_node import RefinementConfig, RefinementExpertNode
from facet0_ros.observation import stamp_seconds, time_msg
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.policy_backend import ScriptedBackend
from facet0_sim.expert import ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.wire import decode_chunk, encode_chunk

NODE = "refinement_expert"
PERIOD = load_contract().chunk_layout.row_period_s
HELD = RamScene(tcp_pose=(np.array([0.5, 0.07, 0.12]), np.diag([1.0, -1.0, -1.0])),
                part_pose=(np.array([0.5, 0.07, 0.085]), np.eye(3)), part_held=True, gripper_opening=0.05)


def coarse_chunk(offset: float = 0.0) -> np.ndarray:
    """(50, 13) rows moving 1 mm per row along x from (0.4 + offset, 0, 0.2), gripper open."""
    chunk = np.zeros((50, 13))
    chunk[:, 0] = 0.4 + offset + 0.001 * np.arange(50)
    chunk[:, 2], chunk[:, 3], chunk[:, 6] = 0.2, np.pi, 1.0
    return chunk


def _observation(now_s: float, subgoal_index: int, wrench_valid: bool = True) -> PolicyObservation:
    return PolicyObservation(
        time_s=now_s, images={}, image_age_s={v: 0.0 for v in VIEWS}, image_mask=np.ones(3, bool),
        instruction="", subgoal=TASKS.get("ram").subgoals[subgoal_index], subgoal_index=subgoal_index,
        task_rotation=np.diag([1.0, -1.0, -1.0]), kinematic_state=np.zeros(7), state_valid=True,
        wrench_ticks_s=data_ticks(now_s, 10), wrench_history=np.zeros((10, 6)),
        wrench_mask=np.full(10, wrench_valid), privileged=HELD.view(subgoal_index, now_s))


def test_core_passes_through_shifted_rows_in_free_space() -> None:
    core = RefinementCore(RefinementConfig(), ScriptedBackend(BackendConfig()), PERIOD)
    coarse = StampedChunk(10.0, coarse_chunk())
    decision = core.step(_observation(10.0 + 0.21, subgoal_index=1), coarse)  # 3 rows (0.2 s) elapsed
    assert decision.mode == "pass_through"
    assert decision.stamp_s == pytest.approx(10.0 + 3 * PERIOD)
    assert np.array_equal(decision.chunk, advance_chunk(coarse.chunk, 3))
    assert decision.chunk[0, 0] == pytest.approx(0.403) and np.all(decision.chunk[-3:] == coarse.chunk[-1])
    stale = core.step(_observation(10.6, subgoal_index=1), coarse)  # older than coarse_max_age_s
    assert stale.chunk is None and "coarse chunk" in stale.reason


def test_core_refines_contact_critical_subgoals_with_the_expert() -> None:
    core = RefinementCore(RefinementConfig(), ScriptedBackend(BackendConfig()), PERIOD)
    decision = core.step(_observation(10.05, subgoal_index=2), StampedChunk(10.0, coarse_chunk()))
    expected = ScriptedExpert(make_fixture("ram")).plan(HELD.view(2, 10.05))
    assert decision.mode == "refine" and decision.stamp_s == 10.0  # the rows of the coarse chunk it was given
    assert np.array_equal(decision.chunk[:, :7], expected)
    assert not np.allclose(decision.chunk[0, :7], coarse_chunk()[1, :7])
    no_coarse = core.step(_observation(10.1, subgoal_index=2), None)  # active mode does not need it
    assert no_coarse.mode == "refine"
    held = core.step(_observation(10.15, subgoal_index=2, wrench_valid=False), None)
    assert held.chunk is None and "wrench stale" in held.reason


def test_the_passthrough_backend_refines_to_the_rows_the_core_passes_through() -> None:
    """The refinement ablation: on a contact-critical sub-goal the passthrough backend publishes the rows the
    core's own pass-through publishes in free space, stamped alike (a refined chunk keeps the rows of the
    coarse chunk it refines), and holds where that holds."""
    core = RefinementCore(RefinementConfig(), PassThroughBackend(BackendConfig()), PERIOD)
    coarse = StampedChunk(10.0, coarse_chunk())
    now = 10.0 + 0.21  # 3 rows elapsed
    refined = core.step(_observation(now, subgoal_index=2), coarse)  # align: contact-critical
    passed = core.step(_observation(now, subgoal_index=1), coarse)  # hold: free space
    assert (refined.mode, passed.mode) == ("refine", "pass_through")
    assert np.array_equal(refined.chunk, passed.chunk) and np.array_equal(refined.chunk, advance_chunk(coarse.chunk, 3))
    assert refined.stamp_s == passed.stamp_s == pytest.approx(10.0 + 3 * PERIOD)
    for stale in (None, StampedChunk(now - 0.6, coarse_chunk())):  # missing, older than coarse_max_age_s
        held = core.step(_observation(now, subgoal_index=2), stale)
        assert held.chunk is None and "coarse chunk" in held.reason


def _start(ros, subgoal_index: int, scene: RamScene = RamScene()) -> tuple[RefinementExpertNode, PolicyInputs, list]:
    node = ros.add(RefinementExpertNode(context=ros.context, parameter_overrides=SIM_TIME))
    refined = ros.collect("/policy/refined_chunk")
    inputs = PolicyInputs(ros, scene)
    inputs.wait_for()
    assert ros.wait_for_subscribers("/policy/coarse_chunk")
    inputs.set_subgoal(subgoal_index)
    inputs.advance(0.1)
    return node, inputs, refined


def test_node_passes_the_coarse_chunk_through_on_free_space_subgoals(ros) -> None:
    node, inputs, refined = _start(ros, subgoal_index=1)  # hold: free space
    coarse_stamp = inputs.now
    inputs.publish("/policy/coarse_chunk", to_msg(encode_chunk(coarse_chunk()), time_msg(coarse_stamp)))
    inputs.advance(0.45)
    assert len(refined) >= 6
    shifts = set()
    for msg in refined:
        rows = round((stamp_seconds(msg.header.stamp) - coarse_stamp) / PERIOD)
        assert stamp_seconds(msg.header.stamp) == pytest.approx(coarse_stamp + rows * PERIOD, abs=1e-6)
        assert np.array_equal(decode_chunk(msg), advance_chunk(coarse_chunk(), rows))
        shifts.add(rows)
    assert shifts >= {0, 1, 2, 3, 4, 5}  # 20 Hz decisions step through the 15 Hz rows
    assert node.last_decision.mode == "pass_through"
    inputs.advance(0.3)  # no new coarse chunk: beyond coarse_max_age_s the node holds
    assert node.last_decision.chunk is None and "coarse chunk" in node.last_decision.reason


def test_node_refines_contact_critical_subgoals(ros) -> None:
    node, inputs, refined = _start(ros, subgoal_index=2, scene=HELD)  # align: contact-critical
    diagnostics = ros.collect("/diagnostics")
    inputs.publish("/policy/coarse_chunk", to_msg(encode_chunk(coarse_chunk()), time_msg(inputs.now)))
    inputs.advance(1.1)
    assert len(refined) >= 15  # 20 Hz for ~1 s
    expected = ScriptedExpert(make_fixture("ram")).plan(HELD.view(2, inputs.now))
    for msg in refined[-5:]:
        chunk = decode_chunk(msg)
        assert np.allclose(chunk[:, :7], expected) and not np.allclose(chunk[0, :7], coarse_chunk()[0, :7])
    status = latest_status(diagnostics, NODE)
    assert status is not None and status_values(status)["mode"] == "refine"
    assert float(status_values(status)["inference_latency_ms_p50"]) > 0.0
    inputs.state_on = False  # state and wrench stop: the node holds once they are older than 0.05 s
    stopped_at = inputs.now
    inputs.advance(0.3)
    assert max(stamp_seconds(m.header.stamp) for m in refined) <= stopped_at + 0.05 + 0.011
    assert node.last_decision.chunk is None and "stale" in node.last_decision.reason
