"""coarse_policy: the core's hold rules, the real node on sim time (chunks at its rate, holding on stale images), and
the backend, checkpoint and device parameters both policy nodes pass into the BackendConfig."""
from __future__ import annotations

import dataclasses
import importlib
from pathlib import Path

import numpy as np
import pytest
from policy_doubles import ZeroPolicy
from policy_helpers import (
    SIM_TIME,
    PolicyInputs,
    RamScene,
    latest_status,
    status_values,
)

from facet0_policy.interface import (
    VIEWS,
    BackendConfig,
    BackendEntry,
    BackendRegistry,
    PolicyObservation,
    data_ticks,
)
from facet0_ros.cores.coarse_policy import CoarsePolicyCore
from facet0_ros.nodes.coarse_policy_node import CoarsePolicyConfig, CoarsePolicyNode
from facet0_ros.nodes.refinement_expert_node import RefinementExpertNode
from facet0_ros.policy_backend import ScriptedBackend
from facet0_sim.expert import ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.params import ParameterError, check_node_args
from msg_schemas.wire import decode_chunk

NODE = "coarse_policy"


def _observation(image_age_s: float, state_valid: bool = True) -> PolicyObservation:
    return PolicyObservation(
        time_s=2.0,
        images={},
        image_age_s={v: image_age_s for v in VIEWS},
        image_mask=np.full(3, image_age_s <= 0.2),
        instruction="",
        subgoal=None,
        subgoal_index=-1,
        task_rotation=np.eye(3),
        kinematic_state=np.zeros(7),
        state_valid=state_valid,
        wrench_ticks_s=data_ticks(2.0, 10),
        wrench_history=np.zeros((10, 6)),
        wrench_mask=np.zeros(10, bool),
    )


def test_core_holds_on_stale_images_then_stale_state_then_no_subgoal() -> None:
    core = CoarsePolicyCore(CoarsePolicyConfig(), ScriptedBackend(BackendConfig()))
    stale = core.step(_observation(0.5))
    assert (
        stale.chunk is None
        and stale.mode == "hold"
        and "images stale" in stale.reason
        and "wrist 0.5 s" in stale.reason
    )
    assert "kinematic state stale" in core.step(_observation(0.05, state_valid=False)).reason
    assert core.step(_observation(0.05)).reason == "no sub-goal yet"


def test_bad_parameters_are_refused_naming_the_key() -> None:
    with pytest.raises(ParameterError, match=r"'rate_hz' = 20.0 is out of range, expected double in \[5.0, 10.0\]"):
        CoarsePolicyNode(parameter_overrides={"rate_hz": 20.0})
    with pytest.raises(ValueError, match="horizon = 40, the contract's chunk_layout fixes it to 50"):
        CoarsePolicyConfig(horizon=40)
    with pytest.raises(
        ParameterError, match=r"'device' = 'tpu' is not allowed, expected string one of \['cpu', 'cuda'\]"
    ):
        CoarsePolicyNode(parameter_overrides={"device": "tpu"})
    with pytest.raises(
        ValueError, match="CoarsePolicyConfig: BackendConfig.checkpoint = '/nonexistent/w.pt': no such file"
    ):
        CoarsePolicyConfig(checkpoint="/nonexistent/w.pt")


@pytest.mark.parametrize("rate_hz", [5.0, 10.0])
def test_publishes_the_experts_chunks_at_its_rate(ros, rate_hz: float) -> None:
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides={**SIM_TIME, "rate_hz": rate_hz}))
    chunks = ros.collect("/policy/coarse_chunk")
    inputs = PolicyInputs(ros)
    inputs.wait_for()
    inputs.set_subgoal(0)
    inputs.advance(0.3)  # inputs and the sub-goal arrive (a decision before they do holds)
    first, holds_before = len(chunks), node.holds
    inputs.advance(2.0)
    published = chunks[first:]
    assert abs(len(published) - 2.0 * rate_hz) <= 1, len(published)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in published])
    assert np.allclose(np.diff(stamps), 1.0 / rate_hz, atol=0.011)  # sim time, one clock step of slack
    expected = ScriptedExpert(make_fixture("ram")).plan(RamScene().view(0, stamps[0]))  # toward the pre-grasp pose
    chunk = decode_chunk(published[-1])
    assert chunk.shape == (50, 13) and np.allclose(chunk[:, :7], expected)
    assert np.all(chunk[:, 7:] == 0.0)  # free space: no wrench expected
    assert node.active and node.holds == holds_before


def test_an_execution_horizon_runs_each_chunk_that_long_without_counting_holds(ros) -> None:
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides={**SIM_TIME, "rate_hz": 10.0,
                                                                             "execution_horizon_s": 0.5}))
    chunks = ros.collect("/policy/coarse_chunk")
    inputs = PolicyInputs(ros)
    inputs.wait_for()
    inputs.set_subgoal(0)
    inputs.advance(0.3)
    first, holds_before = len(chunks), node.holds
    inputs.advance(2.0)
    stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in chunks[first:]])
    assert abs(len(stamps) - 4) <= 1 and np.allclose(np.diff(stamps), 0.5, atol=0.011)  # one chunk per 0.5 s
    assert node.holds == holds_before and node.last_decision.mode in ("execute", "infer")  # between chunks: no hold
    node.trigger_deactivate()
    node.trigger_activate()  # a new trial: the next decision publishes at once
    count = len(chunks)
    inputs.advance(0.15)
    assert len(chunks) == count + 1


def test_the_core_keeps_the_chunk_in_force_within_its_horizon_and_forgets_it_on_reset() -> None:
    core = CoarsePolicyCore(CoarsePolicyConfig(execution_horizon_s=0.3), ZeroPolicy(BackendConfig()))
    fresh = dataclasses.replace(_observation(0.05), subgoal=TASKS.get("ram").subgoals[0], subgoal_index=0)
    decisions = [core.step(dataclasses.replace(fresh, time_s=2.0 + 0.1 * i)) for i in range(7)]
    assert [d.mode for d in decisions] == ["infer", "execute", "execute", "infer", "execute", "execute", "infer"]
    assert not any(d.holds for d in decisions) and all(d.chunk is None for d in decisions if d.mode == "execute")
    core.reset()
    assert core.step(dataclasses.replace(fresh, time_s=2.65)).mode == "infer"
    stale = core.step(dataclasses.replace(fresh, time_s=2.7, state_valid=False))
    assert stale.holds and stale.mode == "hold"  # a missing input is a hold, whatever the horizon


def test_holds_on_stale_images_and_warns(ros) -> None:
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides={
        **SIM_TIME, "image_max_age_s": 0.2, "backend": "recording"}, backends=_recording_registry()))
    chunks = ros.collect("/policy/coarse_chunk")
    diagnostics = ros.collect("/diagnostics")
    inputs = PolicyInputs(ros)
    inputs.wait_for(privileged=False)
    inputs.set_subgoal(0)
    inputs.advance(1.2)
    assert chunks and latest_status(diagnostics, NODE).level == b"\x00"  # OK while frames arrive
    inputs.images_on = False
    stopped_at = inputs.now
    inputs.advance(2.2)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in chunks]
    assert max(stamps) <= stopped_at + 0.2 + 0.1  # no chunk once the last frame is older than 0.2 s
    assert node.holds >= 15 and "images stale" in node.last_decision.reason
    status = latest_status(diagnostics, NODE)
    assert status.level == b"\x01" and "/camera/" in status.message  # WARN naming the stale view
    assert "images stale" in status_values(status)["hold_reason"]
    inputs.images_on = True  # frames return: so do the chunks
    count = len(chunks)
    inputs.advance(0.5)
    assert len(chunks) >= count + 3


def test_a_backend_that_reads_no_frames_subscribes_no_camera_and_never_holds_for_one(ros) -> None:
    registry = BackendRegistry(entry_points=())
    registry.register("blind", BackendEntry(ZeroPolicy, cameras=False, description="test: reads no frames"))
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides={**SIM_TIME, "backend": "blind"},
                                    backends=registry))
    chunks = ros.collect("/policy/coarse_chunk")
    inputs = PolicyInputs(ros)
    inputs.images_on = False  # no camera at all
    inputs.wait_for(privileged=False)
    inputs.set_subgoal(0)
    inputs.advance(1.5)
    assert not node.backend_entry.cameras and node.assembler.config.views == ()
    assert not [name for name, _ in node.get_subscriber_names_and_types_by_node(NODE, "/")
                if name.startswith("/camera/")]
    assert len(chunks) >= 12 and "images" not in node.last_decision.reason


def test_deactivate_stops_chunks_and_forgets_inputs(ros) -> None:
    node = ros.add(CoarsePolicyNode(context=ros.context, parameter_overrides=SIM_TIME))
    chunks = ros.collect("/policy/coarse_chunk")
    inputs = PolicyInputs(ros)
    inputs.wait_for()
    inputs.set_subgoal(0)
    inputs.advance(0.5)
    assert chunks and node.backend.calls > 0
    node.trigger_deactivate()
    observation = node.assembler.build(inputs.now)  # the last readings are forgotten, the sub-goal kept
    assert not observation.state_valid and not observation.image_mask.any() and observation.subgoal_index == 0
    ros.spin_for(0.2)  # a chunk published just before the deactivation may still be in flight: let it land
    count = len(chunks)
    inputs.advance(0.5)
    assert len(chunks) == count and not node.active
    assert node.start()
    inputs.advance(0.3)
    assert len(chunks) > count  # fresh readings: chunks again


def _recording_registry() -> BackendRegistry:
    registry = BackendRegistry(entry_points=())
    registry.register("recording", BackendEntry(ZeroPolicy, description="test: records its config"))
    return registry


@pytest.mark.parametrize("node_type", [CoarsePolicyNode, RefinementExpertNode])
def test_backend_checkpoint_and_device_parameters_reach_the_backend_config(ros, tmp_path, node_type) -> None:
    checkpoint = tmp_path / "checkpoint"
    checkpoint.mkdir()
    overrides = {**SIM_TIME, "backend": "recording", "checkpoint": str(checkpoint), "device": "cuda",
                 "task": "gpu", "contact_force_n": 2.5}
    node = ros.add(node_type(context=ros.context, parameter_overrides=overrides, backends=_recording_registry()))
    assert node.active and isinstance(node.backend.backend, ZeroPolicy)
    assert node.backend.backend.config == BackendConfig(
        task="gpu", horizon=50, row_period_s=load_contract().chunk_layout.row_period_s, contact_force_n=2.5,
        checkpoint=str(checkpoint), device="cuda")
    assert not node.backend_entry.privileged and node.assembler.privileged is False  # no /sim/expert_view


def test_an_unknown_backend_fails_at_start_naming_the_closest(ros) -> None:
    with pytest.raises(KeyError, match="unknown policy backend 'recordng'.*did you mean 'recording'"):
        CoarsePolicyNode(context=ros.context, parameter_overrides={**SIM_TIME, "backend": "recordng"},
                         backends=_recording_registry())


@pytest.mark.parametrize("node_type", [CoarsePolicyNode, RefinementExpertNode])
def test_policy_params_files_validate_and_set_backend_checkpoint_and_device(node_type) -> None:
    module = importlib.import_module(node_type.__module__)
    path = Path(__file__).resolve().parents[2] / "params" / f"{module.NODE_NAME}.yaml"
    values = check_node_args(["--ros-args", "--params-file", str(path)], module.SCHEMA)
    assert set(values) == set(module.SCHEMA.names())
    assert (values["backend"], values["checkpoint"], values["device"]) == ("scripted", "", "cpu")
