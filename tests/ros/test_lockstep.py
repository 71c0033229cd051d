"""Lockstep: spin-until-idle, /clock-driven timers, bit-for-bit reproducibility, a whole RAM trial in one process."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
import rclpy
from lockstep_helpers import probe, start_trial
from rclpy.parameter import Parameter
from std_msgs.msg import Float64, Float64MultiArray

from facet0_ros import expert_view
from facet0_ros.lockstep import LockstepCell, LockstepConfig, sim_time_node, spin_until_idle
from facet0_ros.nodes.hybrid_controller_node import HybridControllerNode
from facet0_ros.plumbing import topics
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.expert import ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.robot import GRIPPER_MAX_WIDTH
from msg_schemas.wire import decode_expert_view, decode_subgoal, decode_trial_record, encode_chunk


def test_spin_until_idle_runs_a_whole_chain_of_callbacks(ros):
    relay = ros.add(__import__("rclpy").create_node("relay", context=ros.context))
    out = topics.create_publisher(relay, "/gripper/command", managed=False)
    received = ros.collect("/gripper/command")
    topics.create_subscription(relay, "/arm/effort_command", lambda msg: out.publish(Float64(data=msg.data[0])))
    assert ros.wait_for_subscribers("/arm/effort_command")

    ros.publish("/arm/effort_command", Float64MultiArray(data=[2.5] * 7))
    ran = spin_until_idle(ros.executor)
    assert ran >= 2 and [m.data for m in received] == [2.5]  # relayed within the same tick
    assert spin_until_idle(ros.executor) == 0


def test_config_is_validated_naming_the_field():
    with pytest.raises(KeyError, match="did you mean 'ram'"):
        LockstepConfig(task="rma")
    with pytest.raises(ValueError, match="trial_timeout_s"):
        LockstepConfig(trial_timeout_s=0.0)


def _expert_node(context):
    """A deterministic decider: the scripted expert on /sim/expert_view, one chunk (its plan) per 50 ms."""
    node = sim_time_node("expert", context)
    expert, latest = ScriptedExpert(make_fixture("ram")), {}
    for name in ("/sim/expert_view", "/arm/ee_pose", "/gripper/state", "/task/subgoal"):
        topics.create_subscription(node, name, lambda msg, name=name: latest.__setitem__(name, msg))
    chunks = topics.create_publisher(node, "/policy/refined_chunk")

    def decide() -> None:
        if len(latest) < 4:
            return
        pose = latest["/arm/ee_pose"].pose
        q = pose.orientation
        tcp = (np.array([pose.position.x, pose.position.y, pose.position.z]),
               pin.Quaternion(np.array([q.x, q.y, q.z, q.w])).toRotationMatrix())
        now = node.get_clock().now()
        view = expert_view.expert_observation(
            decode_expert_view(latest["/sim/expert_view"]),
            decode_subgoal(latest["/task/subgoal"]).index,
            tcp,
            now.nanoseconds * 1e-9,
            latest["/gripper/state"].position[0] / GRIPPER_MAX_WIDTH,
        )
        chunk = np.zeros((50, 13))
        chunk[:, :7] = expert.plan(view)
        chunks.publish(to_msg(encode_chunk(chunk), now.to_msg()))

    node.create_timer(0.05, decide)
    return node


def _joint_trajectory(seed: int, seconds: float) -> np.ndarray:
    holder: dict = {}
    config = LockstepConfig(task="ram", base_seed=seed, policy_nodes=False)
    with LockstepCell(config, extra_nodes=(probe(holder), _expert_node)) as cell:
        start_trial(cell, holder["node"])
        trajectory = []
        for _ in range(round(seconds / cell.sim.core.control_period)):
            cell.tick()
            trajectory.append(cell.sim.core.cell.true_arm_joint_positions())
        assert cell.nodes["task_supervisor"].core.state == "running"
    return np.array(trajectory)


def test_two_runs_with_one_seed_give_the_same_joint_trajectory_bit_for_bit():
    first, second = _joint_trajectory(3, 2.0), _joint_trajectory(3, 2.0)
    assert np.ptp(first, axis=0).max() > 1e-3  # the arm moved: the trajectory is not trivially equal
    np.testing.assert_array_equal(first, second)


def test_the_timers_follow_the_clock_and_the_drivers_run_at_the_control_rate():
    holder: dict = {}
    with LockstepCell(LockstepConfig(task="ram", cameras=False, policy_nodes=False),
                      extra_nodes=(probe(holder),)) as cell:
        joints = []
        topics.create_subscription(holder["node"], "/joint_states", joints.append)
        cell.run_for(0.5)
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in joints])
        assert cell.time_s == pytest.approx(0.5)
        np.testing.assert_allclose(np.diff(stamps), 0.005, atol=1e-9)  # one sample per control period
        assert len(joints) == 99


def test_the_isolated_cell_starts_no_parameter_or_lifecycle_services_and_live_parameters_still_apply(ros):
    remote = ("/get_parameters", "/set_parameters", "/change_state", "/get_state")
    harness_node = ros.add(HybridControllerNode(context=ros.context))  # a context other processes can reach
    assert any(s.srv_name.endswith(remote) for s in harness_node.services)
    with LockstepCell(LockstepConfig(task="ram", cameras=False, policy_nodes=False)) as cell:
        offered = {name: [s.srv_name for s in node.services] for name, node in cell.nodes.items()}
        assert not [n for names in offered.values() for n in names if n.endswith(remote)], offered
        assert "/task_supervisor/start_trial" in offered["task_supervisor"]  # the contract's services stay
        controller = cell.nodes["hybrid_controller"]
        assert controller.set_parameters([Parameter("force_kp", value=1.5)])[0].successful
        assert controller.core.controller.config.force_kp == 1.5
        cell.run_for(0.05)
        assert controller.active


@pytest.mark.slow
def test_a_ram_trial_runs_through_the_whole_cell_and_the_chain_advances():
    holder: dict = {}
    with LockstepCell(LockstepConfig(task="ram", trial_timeout_s=40.0), extra_nodes=(probe(holder),)) as cell:
        results, subgoals = [], []
        topics.create_subscription(holder["node"], "/task/trial", lambda m: m.name == "result" and results.append(m))
        topics.create_subscription(holder["node"], "/task/subgoal", subgoals.append)
        start_trial(cell, holder["node"])
        assert cell.run_until(lambda: results, 45.0)
        record = decode_trial_record(results[0])
    # The whole chain completes through the real nodes (expert behind coarse_policy / refinement_expert).
    # Whether it succeeds also depends on the press staying below F_max = 70 N, which the expert's and
    # controller's tuning decides (seed 0 peaked at 73 N when this was written): not asserted here.
    assert record.reason == "complete" and record.metrics.subgoals_completed == 5
    assert [s.completed for s in record.subgoals] == [True] * 5 and len(subgoals) == 5
    assert record.metrics.placement_error_mm < 0.18  # the part entered the slot within the clearance


def test_the_cell_refuses_an_extra_node_on_the_wall_clock():
    # Its timers would follow the wall clock while the cell runs on /clock: what it did in sim time would depend on
    # the machine's speed.
    with pytest.raises(ValueError, match="extra node 'wall_clock_probe' runs on the wall clock"):
        LockstepCell(LockstepConfig(task="ram", cameras=False, policy_nodes=False),
                     extra_nodes=(lambda context: rclpy.create_node("wall_clock_probe", context=context),))
