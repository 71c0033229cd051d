"""The scripted backend behind the policy interface: its entry point, its chunks and predicted wrench, and
TimedBackend."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from facet0_policy.interface import (
    VIEWS,
    BackendConfig,
    MissingInput,
    PolicyObservation,
    data_ticks,
    default_backends,
    make_backend,
)
from facet0_ros.plumbing.messages import to_msg
from facet0_ros.policy_backend import SCRIPTED, ScriptedBackend, TimedBackend
from facet0_sim.expert import ExpertObservation, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.wire import decode_chunk, encode_chunk

FLIP = np.diag([1.0, -1.0, -1.0])  # z down
SLOT = (np.array([0.5, 0.07, 0.06]), FLIP)


def ram_view(subgoal_index: int, tcp_rotation: np.ndarray = FLIP, held: bool = False, time: float = 1.0
             ) -> ExpertObservation:
    """A RAM cell seen by the teleoperator: part on the feeder (or held), tool above it."""
    part = (np.array([0.45, -0.1, 0.02]), np.eye(3))
    press = tuple((SLOT[0] + np.array([x, 0.0, 0.0]), FLIP) for x in (-0.04, 0.04))
    return ExpertObservation(
        time=time,
        subgoal_index=subgoal_index,
        tcp_pose=(np.array([0.45, -0.1, 0.15]), tcp_rotation),
        gripper_opening=1.0,
        part_pose=part,
        part_held=held,
        part_goal_pose=(SLOT[0] + [0.0, 0.0, -0.02], np.eye(3)),
        slot_frame=SLOT,
        press_points=press,
        latches_clicked=(False, False),
    )


def observation(view: ExpertObservation | None, subgoal_index: int, force_n: float = 0.0,
                task: str = "ram", task_rotation: np.ndarray = FLIP) -> PolicyObservation:
    """A policy observation at ``view.time`` whose wrench history reads ``force_n`` N along tool z."""
    time = view.time if view is not None else 1.0
    history = np.zeros((10, 6))
    history[:, 2] = force_n
    return PolicyObservation(
        time_s=time, images={}, image_age_s={v: 0.0 for v in VIEWS}, image_mask=np.ones(3, bool), instruction="",
        subgoal=TASKS.get(task).subgoals[subgoal_index], subgoal_index=subgoal_index, task_rotation=task_rotation,
        kinematic_state=np.zeros(7), state_valid=True,
        wrench_ticks_s=data_ticks(time, 10), wrench_history=history, wrench_mask=np.ones(10, bool),
        privileged=view)


def test_the_scripted_backend_joins_the_registry_through_its_entry_point() -> None:
    """The installed package's entry point (setup.cfg) names SCRIPTED; listing loads nothing, getting loads it."""
    registry = default_backends()
    assert "scripted" in registry.names()
    assert registry.get("scripted") is SCRIPTED and SCRIPTED.privileged
    with pytest.raises(KeyError, match="did you mean 'scripted'"):
        make_backend("scriptd", BackendConfig())


def test_scripted_backend_refuses_an_unknown_task_and_a_checkpoint(tmp_path) -> None:
    with pytest.raises(KeyError, match="unknown task 'rma'.*did you mean 'ram'"):
        ScriptedBackend(BackendConfig(task="rma"))
    weights = tmp_path / "weights.safetensors"
    weights.write_bytes(b"")
    with pytest.raises(ValueError, match="scripted backend has no weights"):
        ScriptedBackend(BackendConfig(checkpoint=str(weights)))


@pytest.mark.parametrize("index", range(5))
def test_scripted_chunk_has_the_contract_layout_and_is_the_experts_plan(index: int) -> None:
    layout = load_contract().chunk_layout
    backend = make_backend("scripted", BackendConfig(task="ram"))
    reference = ScriptedExpert(make_fixture("ram"))
    view = ram_view(index, held=index in (1, 2, 3))
    chunk = backend.infer(observation(view, index))
    assert chunk.shape == (layout.horizon, len(layout.columns)) and chunk.dtype == np.float64
    assert np.all(np.isfinite(chunk))
    assert np.array_equal(chunk[:, :7], reference.plan(view))
    assert np.array_equal(decode_chunk(to_msg(encode_chunk(chunk))), chunk)  # encodes per the contract


def test_scripted_backend_needs_the_privileged_view_and_keeps_no_state_between_decisions() -> None:
    backend = ScriptedBackend(BackendConfig(task="ram"))
    with pytest.raises(MissingInput, match="expert_view"):
        backend.infer(observation(None, 0))
    first = backend.infer(observation(ram_view(0, time=1.0), 0))
    for later in (ram_view(1, held=True, time=5.0), ram_view(0, time=9.0)):
        backend.infer(observation(later, later.subgoal_index))
    assert np.array_equal(backend.infer(observation(ram_view(0, time=20.0), 0)), first)  # time and history unused
    backend.reset()
    assert np.array_equal(backend.infer(observation(ram_view(0, time=1.0), 0)), first)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2, 2.5])
def test_predicted_wrench_in_contact_is_the_reaction_to_the_press_setpoint(yaw: float) -> None:
    """Pressing RAM down with 45 N: the sensor should read 45 N pushing the tool up, whatever its yaw."""
    backend = ScriptedBackend(BackendConfig(task="ram", contact_force_n=1.0))
    press = 4
    setpoint = TASKS.get("ram").subgoals[press].force_setpoint[2]
    tcp_rotation = pin.exp3(np.array([0.0, 0.0, yaw])) @ FLIP
    chunk = backend.infer(observation(ram_view(press, tcp_rotation), press, force_n=-30.0))
    wrench_tool = chunk[:, 7:]
    assert np.all(wrench_tool == wrench_tool[0])  # one prediction for every row
    force_base = tcp_rotation @ wrench_tool[0, :3]
    assert np.allclose(force_base, [0.0, 0.0, setpoint]), force_base
    assert np.allclose(wrench_tool[0, 3:], 0.0)


def test_predicted_wrench_is_zero_in_free_space_and_before_contact() -> None:
    backend = ScriptedBackend(BackendConfig(task="ram", contact_force_n=1.0))
    hold = backend.infer(observation(ram_view(1, held=True), 1, force_n=-30.0))  # no force axes
    assert np.all(hold[:, 7:] == 0.0)
    approach = backend.infer(observation(ram_view(4), 4, force_n=-0.3))  # below the contact threshold
    assert np.all(approach[:, 7:] == 0.0)


def test_predicted_wrench_follows_the_trials_task_frame() -> None:
    """A lever tilted about x: the predicted reaction opposes the setpoint along the tilted lever normal."""
    backend = ScriptedBackend(BackendConfig(task="lever"))
    goal = TASKS.get("lever").subgoals[0]
    tilt = pin.exp3(np.array([0.3, 0.0, 0.0])) @ FLIP  # the trial's lever frame
    view = ram_view(0)
    wrench = backend.expected_wrench(observation(view, 0, force_n=-20.0, task="lever", task_rotation=tilt))
    applied_base = tilt @ (goal.selection[:3] * np.asarray(goal.force_setpoint[:3]))
    assert np.linalg.norm(applied_base) > 1.0
    assert np.allclose(view.tcp_pose[1] @ wrench[:3], -applied_base)


def test_timed_backend_reports_latency_of_each_call() -> None:
    timed = TimedBackend(ScriptedBackend(BackendConfig(task="ram")))
    assert math.isnan(timed.latency_us()["p50"])
    for step in range(5):
        timed.infer(observation(ram_view(0, time=1.0 + 0.1 * step), 0))
    latency = timed.latency_us()
    assert timed.calls == 5 and 0.0 < latency["p50"] <= latency["p99"]
