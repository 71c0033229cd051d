"""cell_sim: the core (judge every period, seeds, publish grids, task frames), the expert-view codec, the node."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from std_srvs.srv import Trigger

from facet0_ros import expert_view
from facet0_ros.cores.cell_sim import CellSimCore, PublishGrid
from facet0_ros.lockstep import spin_until_idle
from facet0_ros.nodes.cell_sim_node import SCHEMA, CellSimConfig, CellSimNode
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.expert import observe
from msg_schemas import wire
from msg_schemas.params import ParameterError
from msg_schemas.wire import decode_judge, decode_reset_reply, decode_task_frames


@pytest.fixture
def core():
    sim = CellSimCore(CellSimConfig(task="ram", mode="lockstep", base_seed=7))
    try:
        yield sim
    finally:
        sim.close()


def test_reset_seeds_follow_base_seed_plus_count_unless_a_seed_is_set(core):
    assert [core.reset() for _ in range(3)] == [7, 8, 9]
    core.config = dataclasses.replace(core.config, seed=42)
    assert core.reset() == 42 and core.reset_id == 4


def test_same_seed_gives_the_same_chassis_pose_and_a_new_seed_another(core):
    core.reset()
    first = core.task_frames().frames["ram_slot"]
    core.config = dataclasses.replace(core.config, seed=7)
    core.reset()
    again = core.task_frames().frames["ram_slot"]
    core.config = dataclasses.replace(core.config, seed=8)
    core.reset()
    other = core.task_frames().frames["ram_slot"]
    np.testing.assert_array_equal(first[0], again[0])
    assert np.linalg.norm(first[0] - other[0]) > 1e-5


def test_the_judge_runs_every_control_period_and_publications_fall_on_their_grids(core):
    core.reset()
    steps = [core.step() for _ in range(200)]  # 1 s at 200 Hz
    assert core.judge.result().steps == 200
    # grid points 0, 1/15, ..., 15/15 s (and 0, 1/20, ..., 1 s), both ends inside the first second
    assert sum(s.judge_due for s in steps) == 16
    assert sum(s.view_due for s in steps) == 21
    assert core.cell.time == pytest.approx(1.0)


def test_a_completed_subgoal_is_reported_once_and_at_once(core, monkeypatch):
    core.reset()
    monkeypatch.setattr(core.judge, "_check", lambda *args: True)
    steps = [core.step() for _ in range(5)]
    assert [s.subgoal_completed for s in steps] == [True, False, False, False, False]
    assert steps[0].judge_due
    core.set_subgoal(1)
    assert core.step().subgoal_completed


def test_publish_grid_keeps_the_mean_rate_exact_when_the_period_is_not_a_whole_number_of_steps():
    grid = PublishGrid(1.0 / 15.0)
    due = sum(grid.due(k * 0.005) for k in range(1, 2001))  # 10 s: points 0, 1/15, ..., 150/15 s
    assert due == 151


def test_expert_view_round_trip_equals_the_fixtures_read_outs(core):
    core.reset()
    data = core.cell.data
    msg = to_msg(wire.encode_expert_view(expert_view.view_of_fixture(core.fixture, data, 1.25)))
    tcp = core.cell.tcp_pose()
    view = wire.decode_expert_view(msg)
    decoded = expert_view.expert_observation(view, 2, tcp, 3.0, gripper_opening=0.5)
    expected = observe(core.fixture, data, 2, tcp, 0.5, 3.0)
    for name in ("part_pose", "part_goal_pose", "slot_frame"):
        for got, want in zip(getattr(decoded, name), getattr(expected, name)):
            np.testing.assert_array_equal(got, want)
    assert decoded.part_held == expected.part_held and decoded.latches_clicked == expected.latches_clicked
    assert len(decoded.press_points) == len(expected.press_points) == 2
    assert view.stamp_s == 1.25 and decoded.time == 3.0 and decoded.gripper_opening == 0.5
    assert [d.label for d in msg.layout.dim] == [label for label, _ in wire.expert.FIELDS]


@pytest.mark.parametrize("corrupt, message", [
    (lambda m: m.data.__setitem__(3, float("nan")), "non-finite"),
    (lambda m: m.data.pop(), "values"),
    (lambda m: setattr(m.layout.dim[1], "label", "pose"), "labels"),
    (lambda m: m.data.__setitem__(4, 5.0), "rotation"),
])
def test_expert_view_decode_rejects_a_malformed_message_naming_the_field(core, corrupt, message):
    msg = to_msg(wire.encode_expert_view(expert_view.view_of_fixture(core.fixture, core.cell.data, 0.0)))
    msg.data = list(msg.data)
    corrupt(msg)
    with pytest.raises(wire.ExpertViewError, match=message):
        wire.decode_expert_view(msg)


def test_node_rejects_bad_parameters_naming_them(ros):
    with pytest.raises(ParameterError, match="'task'.*not allowed"):
        CellSimNode(context=ros.context, parameter_overrides={"task": "rma"})
    with pytest.raises(ParameterError, match="judge_rate_hz"):
        SCHEMA.validate({"judge_rate_hz": 0.0})


def test_lockstep_node_advances_clock_publishes_judge_view_and_resets(ros):
    node = ros.add(CellSimNode(context=ros.context, parameter_overrides={"mode": "lockstep", "base_seed": 3}))
    clocks, judges, views, frames = (ros.collect(t) for t in ("/clock", "/task/judge", "/sim/expert_view",
                                                              "/sim/task_frames"))
    assert ros.spin_until(lambda: frames, 2.0)
    client = topics.create_client(ros.probe, "/cell_sim/reset_trial")
    assert ros.spin_until(client.service_is_ready, 2.0)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done, 2.0) and decode_reset_reply(future.result().message) == wire.ResetReply(1, 3)
    for _ in range(200):
        node.advance()
        spin_until_idle(ros.executor)
    assert ros.spin_until(lambda: len(clocks) >= 200, 2.0)
    stamps = [c.clock.sec + c.clock.nanosec * 1e-9 for c in clocks]
    np.testing.assert_allclose(np.diff(stamps), 0.005, atol=1e-9)
    assert stamps[-1] == pytest.approx(1.0)
    assert ros.spin_until(lambda: len(views) >= 20 and len(judges) >= 15, 2.0)
    verdict = decode_judge(judges[-1])
    assert verdict.reset_id == 1 and verdict.subgoal_index == 0 and verdict.time_s == pytest.approx(1.0)
    assert decode_task_frames(frames[-1]).seed == 3


def test_a_stepped_grid_falls_due_at_the_last_step_at_or_before_each_absolute_point():
    step, period = 0.005, 1.0 / 15.0
    grid = PublishGrid(period, step_s=step)
    grid.restart(202 * step)
    fired = np.array([k * step for k in range(202, 801) if grid.due(k * step)])
    assert fired[0] == 202 * step  # a restart fires at once
    points = np.arange(16, 61) * period  # the grid points after 1.01 s up to 4 s
    assert fired[1:].size == points.size
    assert np.all(fired[1:] <= points + 1e-9) and np.all(points - fired[1:] < step - 1e-9)
