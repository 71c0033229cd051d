"""The light rotation helpers equal Pinocchio's: quaternion -> matrix, log3 (random, near 0, near and at pi),
and the ROS observation's kinematic state is the interface's."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from facet0_policy.interface import kinematic_state, log3, quaternion_matrix
from facet0_ros import observation


def _rotations(rng: np.random.Generator) -> np.ndarray:
    quaternions = rng.normal(size=(500, 4))
    random = [pin.Quaternion(q / np.linalg.norm(q)).toRotationMatrix() for q in quaternions]
    near = []
    for gap in (0.0, 1e-12, 1e-9, 1e-7, 1e-5, 1e-3, 1e-2, 0.1):
        for axis in rng.normal(size=(40, 3)):
            axis /= np.linalg.norm(axis)
            near += [pin.exp3(axis * (np.pi - gap)), pin.exp3(axis * gap)]
    exact_pi = [np.diag(d) for d in ((1.0, -1.0, -1.0), (-1.0, 1.0, -1.0), (-1.0, -1.0, 1.0))]
    return np.array(random + near + exact_pi + [np.eye(3)])


def test_log3_equals_pinocchio_on_random_and_near_pi_rotations():
    rotations = _rotations(np.random.default_rng(0))
    expected = np.array([pin.log3(r) for r in rotations])
    batched = log3(rotations)
    assert np.allclose(batched, expected, rtol=0.0, atol=1e-11)
    assert np.array_equal(np.array([log3(r) for r in rotations]), batched)  # one at a time = batched
    angles = np.linalg.norm(batched, axis=-1)
    assert angles.max() == pytest.approx(np.pi) and angles.min() == 0.0


def test_log3_renormalises_a_slightly_skewed_matrix_as_pinocchio_does():
    rotation = pin.exp3(np.array([0.3, -1.2, 2.0])) + 1e-7 * np.random.default_rng(1).normal(size=(3, 3))
    assert np.allclose(log3(rotation), pin.log3(rotation), rtol=0.0, atol=1e-12)


def test_quaternion_matrix_equals_eigens_and_normalises():
    for q in np.random.default_rng(2).normal(size=(200, 4)):
        expected = pin.Quaternion(q / np.linalg.norm(q)).toRotationMatrix()
        assert np.allclose(quaternion_matrix(3.0 * q), expected, rtol=0.0, atol=2e-15)


def test_the_ros_observation_state_is_the_interface_state():
    rng = np.random.default_rng(3)
    for _ in range(50):
        position, rotation, opening = rng.normal(size=3), pin.exp3(rng.normal(size=3) * 2.0), rng.uniform()
        state = observation.kinematic_state((position, rotation), opening)
        assert np.array_equal(state, kinematic_state(position, rotation, opening))
        assert np.allclose(state[3:6], pin.log3(rotation), rtol=0.0, atol=1e-11)
    batch = kinematic_state(np.zeros((4, 3)), np.repeat(np.eye(3)[None], 4, axis=0), np.full(4, 0.5))
    assert batch.shape == (4, 7) and np.all(batch[:, 6] == 0.5)
