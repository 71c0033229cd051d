"""The hybrid force–position controller on a MuJoCo plant of the arm: tracking, compliance, force, bad data."""
from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from control_plant import SURFACE_TOP, Plant

from facet0_ros.control.hybrid_controller import (
    ControlMode,
    HybridController,
    HybridControllerConfig,
)
from facet0_ros.control.interpolation import InterpolatorConfig, SetpointInterpolator
from facet0_sim.robot import HOME_POSTURE, ArmKinematics
from facet0_sim.tasks.spec import SubGoal

CONFIG = HybridControllerConfig()
FREE = ControlMode()
PRESS_Z = ControlMode(
    selection=np.array([0, 0, 1.0, 0, 0, 0]), force_setpoint=np.array([0, 0, -10.0, 0, 0, 0]), f_max=30.0
)


@pytest.fixture(scope="module")
def kinematics() -> ArmKinematics:
    return ArmKinematics.from_mjcf()


def controller(kinematics: ArmKinematics, **changes) -> HybridController:
    return HybridController(dataclasses.replace(CONFIG, **changes), kinematics)


def smooth_targets(plant: Plant, goal: np.ndarray):
    """A callable step -> (6,) jerk-limited setpoint from the current TCP pose to ``goal`` (6,)."""
    interpolator = SetpointInterpolator(InterpolatorConfig())
    interpolator.reset(np.append(plant.tcp_target(), 1.0))
    interpolator.set_target(np.append(goal, 1.0))
    return lambda _: interpolator.step()[:6]


def assert_torque_rate_bounded(trace, config: HybridControllerConfig = CONFIG) -> None:
    """Between the cycles of a trace (a trace may continue from a controller's earlier run)."""
    steps = np.abs(np.diff(trace.torques, axis=0))
    assert steps.max() <= config.max_torque_step + 1e-9


def rotation_error(rotvec: np.ndarray, target_rotvec: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(pin.exp3(rotvec).T @ pin.exp3(target_rotvec))))


def beyond(target: np.ndarray, depth: float = 0.01) -> np.ndarray:
    """``target`` moved ``depth`` m down, into the surface: a force axis engages on such a target."""
    moved = target.copy()
    moved[2] -= depth
    return moved


def guarded(plant: Plant, start: np.ndarray, depth: float = 0.01, speed: float = 0.01):
    """A callable step -> (6,) target moving from ``start`` down into the surface at ``speed`` m/s,
    ending ``depth`` m below ``start``: a guarded approach, as a policy makes one."""
    def target(step: int) -> np.ndarray:
        moved = start.copy()
        moved[2] -= min(speed * step * CONFIG.period, depth + 0.005)
        return moved
    return target


def settle_above_surface(plant: Plant, ctrl: HybridController, gap: float = 0.005) -> np.ndarray:
    """Bring the TCP to ``gap`` m above the contact height in free space; returns that (6,) target."""
    goal = plant.tcp_target()
    goal[2] = SURFACE_TOP + 0.008 + gap  # the fingertips reach 8 mm below the TCP
    plant.run(ctrl, smooth_targets(plant, goal), FREE, 500)
    return goal


@pytest.mark.parametrize("field, value", [("stiffness", (1.0,) * 5), ("damping_ratio", -0.1), ("max_torque_step", 0.0),
                                          ("wrench_timeout", 0.001), ("torque_limits", (87.0,) * 6),
                                          ("approach_speed", 0.001)])
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        dataclasses.replace(CONFIG, **{field: value})


def test_control_mode_from_subgoal_and_validation():
    subgoal = SubGoal(
        "press", "press down the RAM", force_axes=("z",), force_setpoint=(0, 0, -30.0, 0, 0, 0), f_max=70.0
    )
    mode = ControlMode.from_subgoal(subgoal)
    np.testing.assert_array_equal(mode.selection, [0, 0, 1, 0, 0, 0])
    assert mode.f_max == 70.0 and mode.same_as(ControlMode.from_subgoal(subgoal)) and not mode.same_as(FREE)
    with pytest.raises(ValueError, match="task_rotation"):
        ControlMode(task_rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="selection"):
        ControlMode(selection=np.full(6, 2.0))


def test_tracks_a_cartesian_target_to_sub_millimetre_in_free_space(plant, kinematics):
    ctrl = controller(kinematics)
    goal = plant.tcp_target(np.array([0.06, 0.04, -0.08]), np.array([0.0, 0.2, 0.3]))
    trace = plant.run(ctrl, smooth_targets(plant, goal), FREE, 500)
    final_error = np.linalg.norm(trace.positions[-100:] - goal[:3], axis=1)
    assert final_error.max() < 1e-4  # 0.1 mm over the last 0.5 s
    assert rotation_error(trace.rotvecs[-1], goal[3:]) < 1e-3
    assert_torque_rate_bounded(trace)


def test_a_stiffer_setting_moves_less_under_the_same_external_force(plant, kinematics):
    push = np.array([0.0, 6.0, 0.0])  # N on the hand, base y; below K max_position_error for both
    displacement = {}
    for k in (1000.0, 4000.0):
        plant.reset()
        ctrl = controller(kinematics, stiffness=(k, k, k, 120.0, 120.0, 120.0))
        hold = plant.tcp_target()
        plant.push_hand(push)
        trace = plant.run(ctrl, hold, FREE, 400)
        plant.push_hand(np.zeros(3))
        displacement[k] = trace.positions[-1, 1] - hold[1]
        assert np.all(np.isfinite(trace.positions))
    assert 0.0 < displacement[4000.0] < displacement[1000.0]
    assert displacement[1000.0] == pytest.approx(6.0 / 1000.0, rel=0.3)  # about F / K
    assert displacement[4000.0] / displacement[1000.0] == pytest.approx(0.25, rel=0.3)


def test_regulates_force_against_a_rigid_surface_while_tracking_the_other_axes(plant, kinematics):
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl)
    trace = plant.run(ctrl, guarded(plant, goal), PRESS_Z, 500)
    settled = trace.contact_force[-100:]  # the true normal contact force, from MuJoCo
    # 95 % rather than all samples: the stiff contact shows rare one-physics-step spikes (a contact
    # point switching) that no 200 Hz command produces and the 50 Hz F/T filter does not pass
    assert np.percentile(np.abs(settled - 10.0), 95) < 0.3
    assert abs(np.median(settled) - 10.0) < 0.1
    applied = np.array([-10.0 - o.force_error[2] for o in trace.outputs])  # measured, tool on surface, z
    assert applied.min() > -10.0 * 1.3  # the measured overshoot at contact stays under 30 %
    assert np.abs(trace.positions[:, :2] - goal[:2]).max() < 5e-4  # x, y held to 0.5 mm while pressing
    assert np.abs(trace.outputs[-1].force_error[2]) < 0.5
    assert_torque_rate_bounded(trace)


def test_a_target_behind_the_tool_retracts_a_force_axis_and_one_beyond_engages_it(plant, kinematics):
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl)
    at_start = plant.run(ctrl, goal, PRESS_Z, 200)  # a new mode with the target at the tool: no push
    assert at_start.contact_force.max() == 0.0
    assert np.abs(at_start.positions[-1] - goal[:3]).max() < 5e-4
    pressing = plant.run(ctrl, guarded(plant, goal), PRESS_Z, 400)
    assert abs(np.median(pressing.contact_force[-50:]) - 10.0) < 0.2
    lifted = goal.copy()
    lifted[2] += 0.01
    retracting = plant.run(ctrl, smooth_targets(plant, lifted), PRESS_Z, 400)
    assert retracting.contact_force[-100:].max() == 0.0
    assert np.linalg.norm(retracting.positions[-50:] - lifted[:3], axis=1).max() < 5e-4
    within = beyond(lifted, 0.5 * CONFIG.engage_distance)  # inside the hysteresis band: stays retracted
    steady = plant.run(ctrl, within, PRESS_Z, 200)
    assert np.linalg.norm(steady.positions[-50:] - within[:3], axis=1).max() < 5e-4


def test_force_axis_in_a_rotated_task_frame(plant, kinematics):
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl)
    # task z along base -z (tool approach axis): a positive setpoint presses down
    flipped = np.diag([1.0, -1.0, -1.0])
    mode = ControlMode(selection=np.array([0, 0, 1.0, 0, 0, 0]), task_rotation=flipped,
                       force_setpoint=np.array([0, 0, 8.0, 0, 0, 0]), f_max=30.0)
    trace = plant.run(ctrl, guarded(plant, goal), mode, 500)
    assert abs(np.median(trace.contact_force[-100:]) - 8.0) < 0.1


def test_pose_error_fed_to_the_impedance_is_bounded(plant, kinematics):
    ctrl = controller(kinematics)
    far = plant.tcp_target(np.array([1.0, -1.0, 1.0]), np.array([0.0, 0.0, 2.5]))
    trace = plant.run(ctrl, far, FREE, 40)
    errors = np.array([o.pose_error for o in trace.outputs])
    assert np.linalg.norm(errors[:, :3], axis=1).max() <= CONFIG.max_position_error + 1e-12
    assert np.linalg.norm(errors[:, 3:], axis=1).max() <= CONFIG.max_orientation_error + 1e-12
    wrench = np.array([o.wrench_command for o in trace.outputs])
    stiff = np.asarray(CONFIG.stiffness)
    assert np.linalg.norm(wrench[0, :3]) <= stiff[0] * CONFIG.max_position_error + 1e-9
    assert np.abs(wrench).max(axis=0) @ np.ones(6) < 200.0
    assert_torque_rate_bounded(trace)


def test_torque_change_per_cycle_is_bounded_under_a_target_jump(plant, kinematics):
    ctrl = controller(kinematics, max_torque_step=0.5)
    trace = plant.run(ctrl, plant.tcp_target(np.array([0.0, 0.0, -0.2])), FREE, 100)
    assert_torque_rate_bounded(trace, ctrl.config)
    assert any(o.rate_limited for o in trace.outputs)


def test_commands_closer_than_a_period_share_one_period_of_torque_change_and_a_gap_allows_no_more(kinematics):
    """A loop that resumes after a stall steps twice within one period (the queued sample, then the fresh one):
    at the arm the torque must still change by max_torque_step per period at most, and by no more after a gap."""
    ctrl = controller(kinematics, max_torque_step=0.5)
    kinematics.update(HOME_POSTURE)
    position, rotation = kinematics.tcp_pose()
    far = np.concatenate([position + [0.0, 0.0, -0.2], pin.log3(rotation)])  # saturates the rate limit

    def at(t: float) -> np.ndarray:
        return ctrl.step(HOME_POSTURE, np.zeros(7), far, np.zeros(6), t, FREE, t).torque

    torques = [at(t) for t in (0.005, 0.010)]
    resumed = [at(t) for t in (0.060, 0.060, 0.0625)]
    assert np.abs(torques[1] - torques[0]).max() == pytest.approx(0.5)
    assert np.abs(resumed[0] - torques[1]).max() == pytest.approx(0.5)  # one period's change after a 50 ms gap
    np.testing.assert_array_equal(resumed[1], resumed[0])  # same instant: no change at all
    assert np.abs(resumed[2] - resumed[1]).max() == pytest.approx(0.25, rel=1e-5)  # half a period: half the change
    restarted = at(0.0)  # the clock went back (a sim reset)
    assert np.abs(restarted - resumed[2]).max() == pytest.approx(0.5)


@pytest.mark.parametrize("missing", ["nan", "stale", "invalid"])
def test_a_missing_wrench_holds_position_instead_of_pushing_as_if_zero_force(plant, kinematics, missing):
    def bad(wrench, stamp):
        if missing == "nan":
            return np.full(6, np.nan), stamp, True
        if missing == "stale":
            return np.zeros(6), stamp - 10 * CONFIG.wrench_timeout, True
        return np.zeros(6), stamp, False

    ctrl = controller(kinematics)
    hold = plant.tcp_target()  # 17 cm above the surface: nothing to press on
    trace = plant.run(ctrl, beyond(hold), PRESS_Z, 300, wrench_override=bad)
    assert not any(o.wrench_valid for o in trace.outputs)
    assert np.abs(trace.positions - hold[:3]).max() < 1e-3


def test_a_held_force_axis_is_damped_to_rest_not_to_the_targets_velocity(plant, kinematics):
    """While the wrench is missing, a target still sweeping along a force axis must not drag the tool
    with its velocity: the hold damps toward zero velocity there (it overshot 34 mm in a cell before)."""
    ctrl = controller(kinematics)
    hold = plant.tcp_target()
    sweeping = np.array([0.0, 0.0, -0.2, 0.0, 0.0, 0.0])  # m/s down the force axis
    trace = plant.run(ctrl, beyond(hold, 0.05), PRESS_Z, 300,
                      wrench_override=lambda w, s: (np.full(6, np.nan), s, True), target_twist=sweeping)
    assert np.abs(trace.positions[:, 2] - hold[2]).max() < 1e-3


def test_the_same_press_with_a_zero_wrench_would_drive_the_tool_down(plant, kinematics):
    ctrl = controller(kinematics)
    hold = plant.tcp_target()
    trace = plant.run(ctrl, beyond(hold), PRESS_Z, 300, wrench_override=lambda w, s: (np.zeros(6), s, True))
    assert hold[2] - trace.positions[-1, 2] > 0.01  # what the hold rule prevents when data is missing


def test_force_regulation_resumes_when_the_wrench_returns(plant, kinematics):
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl)
    pressing = plant.run(ctrl, guarded(plant, goal), PRESS_Z, 300)
    dropped = plant.run(ctrl, beyond(goal), PRESS_Z, 60, wrench_override=lambda w, s: (np.full(6, np.nan), s, True))
    assert dropped.contact_force.max() <= 10.5  # held, never rammed
    assert np.abs(dropped.positions - pressing.positions[-1]).max() < 1e-3
    back = plant.run(ctrl, beyond(goal), PRESS_Z, 300)
    assert abs(np.median(back.contact_force[-50:]) - 10.0) < 0.1


def test_with_the_wrench_lost_in_contact_a_force_axis_never_pushes_harder_than_at_loss_nor_past_f_max(
        plant, kinematics):
    """Pressing at 10 N, the wrench goes missing and the hand is lifted 40 N off the surface with the target
    5 cm past it: the hold pulls back toward the pose at loss, but pushes down no harder than the tool pushed
    when the wrench was lost (the hold's impedance alone would ask 25 N), and never past f_max."""
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl)
    pressing = plant.run(ctrl, guarded(plant, goal), PRESS_Z, 300)
    at_loss = float(np.median(pressing.contact_force[-20:]))
    plant.push_hand(np.array([0.0, 0.0, 40.0]))
    try:
        lost = plant.run(ctrl, beyond(goal, 0.05), PRESS_Z, 200,
                         wrench_override=lambda w, s: (np.full(6, np.nan), s, True))
    finally:
        plant.push_hand(np.zeros(3))
    down = np.array([-o.wrench_command[2] for o in lost.outputs])  # the push along F_d (-z)
    assert 9.0 < at_loss < 11.0
    assert np.abs(np.array([o.wrench_command[:2] for o in lost.outputs])).max() < 30.0
    assert down.max() <= min(at_loss, PRESS_Z.f_max) + 0.5, f"pushed {down.max():.1f} N, {at_loss:.1f} N at loss"
    assert lost.positions[-1, 2] - pressing.positions[-1, 2] > 1e-3  # lifted: the hold did not ram it back
    assert lost.contact_force.max() <= at_loss + 0.5


def test_after_a_lost_wrench_a_force_axis_reapproaches_at_the_approach_speed_whatever_the_target_jumps(
        plant, kinematics):
    """3 mm above the surface the wrench goes missing for 0.2 s; when it is back the target has jumped 20 mm past
    the surface (a policy whose guarded move ran on while the arm held): the axis comes down at approach_speed
    (0.088 m/s, the interpolator's pace, before the rule), then regulates F_d."""
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl, gap=0.003)
    plant.run(ctrl, goal, PRESS_Z, 40, wrench_override=lambda w, s: (np.full(6, np.nan), s, True))
    jumped = beyond(goal, 0.02)
    back = plant.run(ctrl, smooth_targets(plant, jumped), PRESS_Z, 600)
    speed = -np.diff(back.positions[:, 2]) / CONFIG.period
    touching = np.flatnonzero(back.contact_force > 0.5)
    assert touching.size, "never reached the surface"
    assert speed[: touching[0]].max() <= CONFIG.approach_speed * 1.3, f"came down at {speed.max():.3f} m/s"
    assert abs(np.median(back.contact_force[-50:]) - 10.0) < 0.5  # then regulates F_d


def test_the_reapproach_limit_lasts_reapproach_time_so_a_free_move_down_a_force_axis_is_slowed_no_longer(
        plant, kinematics):
    ctrl = controller(kinematics)
    start = plant.tcp_target()  # 17 cm above the surface
    plant.run(ctrl, start, PRESS_Z, 40, wrench_override=lambda w, s: (np.full(6, np.nan), s, True))
    back = plant.run(ctrl, smooth_targets(plant, beyond(start, 0.1)), PRESS_Z, 200)
    speed = -np.diff(back.positions[:, 2]) / CONFIG.period
    limited = round(CONFIG.reapproach_time / CONFIG.period)
    assert speed[:limited].max() <= CONFIG.approach_speed * 1.3
    assert speed[limited:].max() > 5 * CONFIG.approach_speed  # then the transit goes on at the target's pace


def test_a_nan_target_keeps_the_last_valid_target(plant, kinematics):
    ctrl = controller(kinematics)
    goal = plant.tcp_target(np.array([0.02, 0.0, -0.02]))
    plant.run(ctrl, smooth_targets(plant, goal), FREE, 300)
    bad = np.full(6, np.nan)
    trace = plant.run(ctrl, bad, FREE, 100)
    assert all(o.target_held for o in trace.outputs)
    assert np.linalg.norm(trace.positions - goal[:3], axis=1).max() < 2e-4
    short = plant.run(ctrl, np.zeros(5), FREE, 20)
    assert all(o.target_held for o in short.outputs)


def test_mode_switch_blends_without_torque_steps(plant, kinematics):
    ctrl = controller(kinematics)
    goal = settle_above_surface(plant, ctrl, gap=0.0)
    pressing = plant.run(ctrl, guarded(plant, goal), PRESS_Z, 300)
    assert pressing.contact_force[-1] == pytest.approx(10.0, abs=0.5)
    switch = plant.run(ctrl, plant.tcp_target(), FREE, 60)  # the next sub-goal starts where the tool is
    blends = [o.blend for o in switch.outputs]
    assert blends[0] < 0.1 and blends[-1] == 1.0 and np.all(np.diff(blends) >= 0.0)
    wrench_steps = np.abs(np.diff([o.wrench_command for o in switch.outputs], axis=0))[:, 2]
    assert not any(o.rate_limited for o in switch.outputs[:20])  # the blend, not the limiter, smooths it
    assert wrench_steps.max() < 1.5  # N per cycle, versus a 10 N step without blending


def test_mode_switch_without_blend_steps_the_wrench(plant, kinematics):
    ctrl = controller(kinematics, blend_time=0.0)
    goal = settle_above_surface(plant, ctrl, gap=0.0)
    plant.run(ctrl, guarded(plant, goal), PRESS_Z, 300)
    switch = plant.run(ctrl, plant.tcp_target(), FREE, 10)
    assert any(o.rate_limited for o in switch.outputs)  # only the torque limiter is left to catch it


def test_reset_clears_the_reference(plant, kinematics):
    ctrl = controller(kinematics)
    plant.run(ctrl, plant.tcp_target(np.array([0.0, 0.03, 0.0])), FREE, 200)
    ctrl.reset()
    here = plant.tcp_target()
    trace = plant.run(ctrl, np.full(6, np.nan), FREE, 100)  # nothing valid after reset: hold where it is
    assert np.linalg.norm(trace.positions - here[:3], axis=1).max() < 5e-4
    assert np.abs(trace.torques[0]).max() <= CONFIG.max_torque_step + 1e-9  # torque history cleared too


def test_nullspace_posture_does_not_disturb_the_tcp(plant, kinematics):
    start = HOME_POSTURE + np.array([0.3, 0.0, -0.3, 0.0, 0.0, 0.0, 0.0])
    plant.reset(start)
    ctrl = controller(kinematics, nullspace_stiffness=20.0)
    hold = plant.tcp_target()
    trace = plant.run(ctrl, hold, FREE, 400)
    assert np.linalg.norm(trace.positions - hold[:3], axis=1).max() < 1e-3
    moved = np.abs(plant.data.qpos[:7] - start).max()
    assert moved > 0.02  # the redundant joint drifted toward the nominal posture
