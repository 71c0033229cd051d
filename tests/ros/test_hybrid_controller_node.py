"""hybrid_controller: the loop core against the cores it wires, stale inputs, live gains, the node end to end."""
from __future__ import annotations

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from facet0_ros.control.hybrid_controller import ControlMode, HybridController
from facet0_ros.control.interpolation import SetpointInterpolator, tcp_state
from facet0_ros.cores.hybrid_controller import ControllerLoop
from facet0_ros.nodes.hybrid_controller_node import HybridControllerNode, HybridControllerNodeConfig
from facet0_ros.plumbing.messages import to_msg
from facet0_sim.robot import HOME_POSTURE, ArmKinematics
from facet0_sim.tasks import TASKS
from msg_schemas.params import ParameterError
from msg_schemas.wire import StopState, encode_stop_state

# press: task-frame z (pointing down, into the slot) force-regulated at 45 N
PRESS = ControlMode.from_subgoal(TASKS.get("ram").subgoals[4], np.diag([1.0, -1.0, -1.0]))
ZERO = np.zeros(7)


@pytest.fixture
def loop():
    return ControllerLoop(HybridControllerNodeConfig(), ArmKinematics.from_mjcf())


def home_target(kinematics: ArmKinematics, dz: float = 0.0) -> np.ndarray:
    kinematics.update(HOME_POSTURE)
    target = tcp_state(*kinematics.tcp_pose(), 1.0)
    target[2] += dz
    return target


def test_with_fresh_inputs_the_loop_equals_the_interpolator_and_controller_it_wires(loop):
    kinematics = ArmKinematics.from_mjcf()
    target = home_target(kinematics, dz=-0.02)
    reference = HybridController(HybridControllerNodeConfig().controller(), kinematics)
    interpolator = SetpointInterpolator(HybridControllerNodeConfig().interpolation())
    interpolator.reset(home_target(ArmKinematics.from_mjcf()))
    interpolator.set_target(target)
    loop.on_gripper_width(0.08)
    loop.on_target(target, stamp_s=0.0, now_s=0.0)
    for k in range(1, 6):
        now = 0.005 * k
        loop.on_joint_state(HOME_POSTURE, ZERO, now)
        loop.on_wrench(np.zeros(6), now, now)
        command = loop.step(now)
        setpoint = interpolator.step()
        expected = reference.step(HOME_POSTURE, ZERO, setpoint[:6], np.zeros(6), now, ControlMode(), now,
                                  target_twist=interpolator.twist)
        np.testing.assert_array_equal(command.torque, expected.torque)
    assert loop.latency_percentiles()[0] == pytest.approx(0.005)


def test_a_stale_wrench_is_missing_to_the_controller_never_a_zero_force():
    config = HybridControllerNodeConfig(smoothing_enabled=False)
    loop = ControllerLoop(config, ArmKinematics.from_mjcf())
    reference = HybridController(config.controller(), ArmKinematics.from_mjcf())
    target = home_target(loop.kinematics, dz=-0.05)
    loop.mode = PRESS
    loop.on_target(target, 0.0, 0.0)
    fresh_steps = []
    for k in range(1, 41):
        now = 0.005 * k
        loop.on_joint_state(HOME_POSTURE, ZERO, now)
        if k <= 20:
            loop.on_wrench(np.full(6, 0.1), now, now)
        command = loop.step(now)
        fresh = now - 0.005 * min(k, 20) <= config.wrench_timeout_s
        expected = reference.step(HOME_POSTURE, ZERO, target[:6], np.full(6, 0.1) if fresh else np.full(6, np.nan),
                                  0.005 * min(k, 20), PRESS, now, wrench_valid=fresh)
        np.testing.assert_array_equal(command.torque, expected.torque)
        assert command.wrench_fresh == fresh == command.output.wrench_valid
        fresh_steps.append(fresh)
    assert fresh_steps.count(False) == 20 - round(config.wrench_timeout_s / 0.005)
    assert loop.stale_wrench_steps == fresh_steps.count(False)


def test_no_fresh_joint_state_commands_nothing(loop):
    assert loop.step(0.0) is None
    loop.on_joint_state(HOME_POSTURE, ZERO, 0.0)
    assert loop.step(0.01) is not None
    assert loop.step(0.01 + 2 * HybridControllerNodeConfig().joint_state_timeout_s) is None


def test_a_live_gain_change_takes_effect_and_a_stiffer_setting_pushes_harder(loop):
    target = home_target(loop.kinematics, dz=-0.002)

    def z_wrench(kp: float) -> float:
        loop.set_gains(HybridControllerNodeConfig(force_kp=kp, smoothing_enabled=False))
        loop.reset()
        loop.mode = ControlMode()
        loop.on_target(target, 0.0, 0.0)
        loop.on_joint_state(HOME_POSTURE, ZERO, 0.005)
        loop.on_wrench(np.zeros(6), 0.005, 0.005)
        return loop.step(0.005).output.wrench_command[2]

    stiff = HybridControllerNodeConfig(stiffness=(5000.0,) * 3 + (120.0,) * 3, smoothing_enabled=False)
    soft = ControllerLoop(HybridControllerNodeConfig(smoothing_enabled=False), ArmKinematics.from_mjcf())
    hard = ControllerLoop(stiff, ArmKinematics.from_mjcf())
    forces = []
    for core in (soft, hard):
        core.on_target(target, 0.0, 0.0)
        core.on_joint_state(HOME_POSTURE, ZERO, 0.005)
        core.on_wrench(np.zeros(6), 0.005, 0.005)
        forces.append(core.step(0.005).output.wrench_command[2])
    assert forces[1] == pytest.approx(2.0 * forces[0], rel=1e-6)  # W = K e: twice K, twice the pull
    assert z_wrench(0.5) == pytest.approx(z_wrench(2.0))  # kp acts on force axes only


def test_bad_parameters_are_refused_naming_them(ros):
    with pytest.raises(ParameterError, match="rate_hz"):
        HybridControllerNode(context=ros.context, parameter_overrides={"rate_hz": 5.0})
    with pytest.raises(ValueError, match="approach_speed"):
        HybridControllerNodeConfig(approach_speed=0.001)


def test_node_commands_torque_per_joint_state_and_changes_scalar_gains_live(ros):
    node = ros.add(HybridControllerNode(context=ros.context))
    efforts, grippers = ros.collect("/arm/effort_command"), ros.collect("/gripper/command")
    assert ros.wait_for_subscribers("/joint_states")
    for _ in range(5):
        ros.publish("/joint_states", JointState(name=[f"joint{i}" for i in range(1, 8)], position=HOME_POSTURE.tolist(),
                                                velocity=[0.0] * 7, effort=[0.0] * 7))
        ros.spin_for(0.01)
    assert ros.spin_until(lambda: len(efforts) >= 5 and grippers, 2.0)
    assert len(efforts[-1].data) == 7 and all(math.isfinite(t) for t in efforts[-1].data)
    assert grippers[-1].data == 1.0
    assert node.set_parameters([Parameter("force_kp", value=1.5)])[0].successful
    assert node.core.controller.config.force_kp == 1.5
    result = node.set_parameters([Parameter("stiffness", value=[1.0] * 6)])[0]
    assert not result.successful and "read-only" in result.reason


def test_a_protective_stop_holds_the_measured_pose_at_rest_and_ignores_targets_until_released(loop):
    """The first step after stop() resets the setpoint to the measured TCP (zero velocity), on every axis
    in position (the press mode's force axis no longer pushes); targets are ignored until release()."""
    kinematics = ArmKinematics.from_mjcf()
    loop.mode = PRESS
    loop.on_target(home_target(kinematics, dz=-0.03), 0.0, 0.0)
    for k in range(1, 11):  # moving toward a target 3 cm below
        loop.on_joint_state(HOME_POSTURE, ZERO, 0.005 * k)
        moving = loop.step(0.005 * k)
    assert np.linalg.norm(moving.setpoint[:3] - home_target(kinematics)[:3]) > 1e-4
    stopped_q = HOME_POSTURE + 0.01
    loop.stop()
    loop.on_target(home_target(kinematics, dz=+0.05), 0.0, 0.06)  # the policy keeps sending
    kinematics.update(stopped_q)
    measured = tcp_state(*kinematics.tcp_pose(), 1.0)
    setpoints = []
    for k in range(12, 40):
        loop.on_joint_state(stopped_q, ZERO, 0.005 * k)
        command = loop.step(0.005 * k)
        setpoints.append(command.setpoint)
        assert command.stopped
    np.testing.assert_allclose(setpoints, np.tile(measured, (len(setpoints), 1)), atol=1e-12)
    np.testing.assert_array_equal(loop.interpolator.twist, np.zeros(6))
    assert loop.ignored_targets == 1
    loop.reset()  # a trial start does not clear a stop
    assert loop.stopped
    loop.release()
    loop.on_target(home_target(kinematics, dz=-0.03), 0.0, 0.2)
    loop.on_joint_state(stopped_q, ZERO, 0.2)
    command = loop.step(0.2)
    assert not command.stopped and loop.ignored_targets == 1
    assert command.setpoint[2] < measured[2]  # following the new target again


def test_node_takes_a_latched_stop_state_and_takes_an_unreadable_one_as_a_stop(ros):
    node = ros.add(HybridControllerNode(context=ros.context))
    ros.publish("/safety/stop_state", to_msg(encode_stop_state(StopState(True, "test", 1.0, 1))))  # before matching
    assert ros.spin_until(lambda: node.core.stopped, 5.0)  # latched: delivered once matched
    ros.publish("/safety/stop_state", to_msg(encode_stop_state(StopState(False, "reset", 2.0, 1))))
    assert ros.spin_until(lambda: not node.core.stopped, 2.0)
    ros.publish("/safety/stop_state", DiagnosticStatus(name="protective_stop", message="no values"))
    assert ros.spin_until(lambda: node.core.stopped, 2.0)
