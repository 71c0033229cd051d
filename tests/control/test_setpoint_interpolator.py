"""The jerk-limited SE(3) setpoint interpolator: limits respected, target reached, smooth re-targeting."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from facet0_ros.control.interpolation import (
    InterpolatorConfig,
    SetpointInterpolator,
    canonical_rotation_vector,
)

CONFIG = InterpolatorConfig()
DT = CONFIG.period
DOWN = np.array([np.pi, 0.0, 0.0])
START = np.array([0.5, 0.0, 0.3, *DOWN, 1.0])


def run(interpolator: SetpointInterpolator, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """(steps, 7) setpoints and (steps, 6) twists."""
    poses, twists = [], []
    for _ in range(steps):
        poses.append(interpolator.step())
        twists.append(interpolator.twist)
    return np.array(poses), np.array(twists)


def body_rotation_increments(poses: np.ndarray) -> np.ndarray:
    """(N-1, 3) rotation vectors of consecutive relative rotations (base axes), rad."""
    return np.array([pin.exp3(a[3:6]) @ pin.log3(pin.exp3(a[3:6]).T @ pin.exp3(b[3:6]))
                     for a, b in zip(poses[:-1], poses[1:])])


def finite_differences(values: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    velocity = np.diff(values, axis=0) / DT
    acceleration = np.diff(velocity, axis=0) / DT
    return velocity, acceleration, np.diff(acceleration, axis=0) / DT


def target_from(start: np.ndarray, shift: np.ndarray, tool_rotation: np.ndarray, gripper: float) -> np.ndarray:
    rotvec = pin.log3(pin.exp3(start[3:6]) @ pin.exp3(tool_rotation))
    return np.array([*(start[:3] + shift), *rotvec, gripper])


@pytest.mark.parametrize("field, value", [("period", 0.0), ("max_linear_velocity", -1.0), ("max_angular_jerk", np.nan)])
def test_config_rejects_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        InterpolatorConfig(**{field: value})


def test_reaches_the_target_within_velocity_acceleration_and_jerk_limits():
    interpolator = SetpointInterpolator(CONFIG)
    interpolator.reset(START)
    target = target_from(START, np.array([0.08, -0.05, -0.1]), np.array([0.0, 0.3, 0.5]), 0.2)
    interpolator.set_target(target)
    poses, twists = run(interpolator, 600)
    assert interpolator.finished
    np.testing.assert_allclose(poses[-1, :3], target[:3], atol=1e-9)
    assert np.linalg.norm(pin.log3(pin.exp3(poses[-1, 3:6]).T @ pin.exp3(target[3:6]))) < 1e-9
    np.testing.assert_allclose(twists[-1], 0.0, atol=1e-9)
    v, a, j = finite_differences(np.vstack([START, poses])[:, :3])
    tol = 1.01
    assert np.abs(v).max() <= CONFIG.max_linear_velocity * tol
    assert np.abs(a).max() <= CONFIG.max_linear_acceleration * tol
    assert np.abs(j).max() <= CONFIG.max_linear_jerk * tol
    angular = np.linalg.norm(body_rotation_increments(np.vstack([START, poses])), axis=1) / DT
    assert angular.max() <= CONFIG.max_angular_velocity * np.sqrt(3) * tol


def test_translation_follows_a_straight_line():
    interpolator = SetpointInterpolator(CONFIG)
    interpolator.reset(START)
    shift = np.array([0.05, 0.02, -0.04])
    interpolator.set_target(target_from(START, shift, np.zeros(3), 1.0))
    poses, _ = run(interpolator, 300)
    offsets = poses[:, :3] - START[:3]
    off_line = offsets - np.outer(offsets @ shift / (shift @ shift), shift)
    assert np.abs(off_line).max() < 1e-9


def test_twist_matches_the_setpoint_motion():
    interpolator = SetpointInterpolator(CONFIG)
    interpolator.reset(START)
    interpolator.set_target(target_from(START, np.array([0.03, 0.0, 0.0]), np.array([0.0, 0.0, 0.4]), 1.0))
    poses, twists = run(interpolator, 200)
    rotations = body_rotation_increments(poses) / DT
    mid = (twists[1:] + twists[:-1]) / 2.0
    np.testing.assert_allclose(np.diff(poses[:, :3], axis=0) / DT, mid[:, :3], atol=2e-3)
    np.testing.assert_allclose(rotations, mid[:, 3:], atol=2e-2)


def test_retargeting_mid_motion_keeps_the_setpoint_smooth():
    interpolator = SetpointInterpolator(CONFIG)
    interpolator.reset(START)
    interpolator.set_target(target_from(START, np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.0, 0.6]), 1.0))
    first, _ = run(interpolator, 60)
    new_target = target_from(START, np.array([0.0, 0.1, 0.0]), np.array([0.0, 0.0, -0.6]), 1.0)
    interpolator.set_target(new_target)
    second, _ = run(interpolator, 600)
    poses = np.vstack([first, second])
    v, a, j = finite_differences(poses[:, :3])
    assert np.abs(a).max() <= CONFIG.max_linear_acceleration * 1.01
    assert np.abs(j).max() <= CONFIG.max_linear_jerk * 1.01
    angular_velocity = body_rotation_increments(poses) / DT
    angular_acceleration = np.diff(angular_velocity, axis=0) / DT
    assert np.abs(angular_acceleration).max() <= CONFIG.max_angular_acceleration * 1.05
    np.testing.assert_allclose(poses[-1, :3], new_target[:3], atol=1e-9)


def test_gripper_is_passed_through_at_once():
    interpolator = SetpointInterpolator(CONFIG)
    interpolator.reset(START)
    interpolator.set_target(target_from(START, np.array([0.05, 0.0, 0.0]), np.zeros(3), 0.0))
    assert interpolator.step()[6] == 0.0


def test_disabled_interpolator_passes_targets_through():
    interpolator = SetpointInterpolator(InterpolatorConfig(enabled=False))
    interpolator.reset(START)
    target = target_from(START, np.array([0.05, 0.0, 0.0]), np.array([0.1, 0.0, 0.0]), 0.4)
    interpolator.set_target(target)
    np.testing.assert_array_equal(interpolator.step(), target)
    np.testing.assert_array_equal(interpolator.twist, np.zeros(6))


def test_step_before_reset_and_nonfinite_target_are_refused():
    interpolator = SetpointInterpolator(CONFIG)
    with pytest.raises(RuntimeError, match="reset"):
        interpolator.step()
    interpolator.reset(START)
    with pytest.raises(ValueError, match="finite"):
        interpolator.set_target(np.full(7, np.nan))


def test_canonical_rotation_vector_is_unique_at_pi():
    rotation = pin.exp3(DOWN)
    np.testing.assert_allclose(canonical_rotation_vector(rotation), DOWN, atol=1e-12)
    np.testing.assert_allclose(canonical_rotation_vector(rotation, -DOWN), -DOWN, atol=1e-12)
    small = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(canonical_rotation_vector(pin.exp3(small), -small), small, atol=1e-12)


def test_a_distance_ruckig_cannot_plan_exactly_is_planned_a_nanometre_off():
    interpolator = SetpointInterpolator(InterpolatorConfig())
    start = np.array([0.54, 0.068, 0.06218675015130148, np.pi, 0.0, 0.0, 1.0])
    interpolator.reset(start)
    goal = start.copy()
    goal[2] = 0.05218675015130147  # 0.01 m + 1 ulp: ruckig 0.19 raises on it as given
    interpolator.set_target(goal)
    for _ in range(400):
        setpoint = interpolator.step()
    assert interpolator.finished
    assert abs(setpoint[2] - goal[2]) < 1e-8
