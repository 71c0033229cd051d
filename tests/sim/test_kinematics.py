"""MuJoCo and Pinocchio, both loading the one robot MJCF, agree on kinematics and dynamics."""
from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from facet0_sim.robot import (
    ARM_DOF,
    ARM_JOINT_NAMES,
    ARM_TORQUE_LIMITS,
    FINGER_JOINT_NAMES,
    FT_SITE,
    HOME_POSTURE,
    TCP_SITE,
    ArmKinematics,
    robot_mjcf_path,
)

N_CONFIGS = 25
POSE_TOL = 1e-6  # m and rotation-matrix entries
JACOBIAN_TOL = 1e-6
# Both sides run exact rigid-body recursions (CRBA) on the same inertias and armature, with the
# fingers at the locked value (0 m) in MuJoCo too, so they agree to floating-point round-off
# (measured ~2e-14 kg·m²); 1e-9 kg·m² leaves room for other BLAS builds and is still ~1e-7 of the
# smallest diagonal entry (the wrist armature, 0.05 kg·m²).
MASS_TOL = 1e-9
TORQUE_TOL = 1e-9  # N·m


@pytest.fixture(scope="module")
def mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_path(str(robot_mjcf_path()))
    return model, mujoco.MjData(model)


@pytest.fixture(scope="module")
def kin() -> ArmKinematics:
    return ArmKinematics.from_mjcf()


def _random_states(kin: ArmKinematics, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(kin.lower_limits, kin.upper_limits), rng.normal(0.0, 1.0, ARM_DOF))
            for _ in range(N_CONFIGS)]


def _mj_set(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, dq: np.ndarray) -> None:
    mujoco.mj_resetData(model, data)
    data.qpos[:ARM_DOF] = q
    data.qvel[:ARM_DOF] = dq
    mujoco.mj_forward(model, data)


def _site(model: mujoco.MjModel, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)


def test_model_layout_and_limits_agree(mj, kin) -> None:
    model, _ = mj
    names = tuple(model.joint(i).name for i in range(model.njnt))
    assert names == ARM_JOINT_NAMES + FINGER_JOINT_NAMES
    assert model.nu == ARM_DOF + 1  # seven torque motors + one gripper servo
    np.testing.assert_allclose(model.jnt_range[:ARM_DOF, 0], kin.lower_limits)
    np.testing.assert_allclose(model.jnt_range[:ARM_DOF, 1], kin.upper_limits)
    np.testing.assert_allclose(model.actuator_ctrlrange[:ARM_DOF, 1], ARM_TORQUE_LIMITS)
    np.testing.assert_allclose(kin.effort_limits, ARM_TORQUE_LIMITS)
    assert np.all(HOME_POSTURE > kin.lower_limits) and np.all(HOME_POSTURE < kin.upper_limits)


@pytest.mark.parametrize("site", [TCP_SITE, FT_SITE])
def test_forward_kinematics_agree(mj, kin, site: str) -> None:
    model, data = mj
    sid = _site(model, site)
    for q, dq in _random_states(kin):
        _mj_set(model, data, q, dq)
        kin.update(q, dq)
        position, rotation = kin.frame_pose(site)
        np.testing.assert_allclose(position, data.site_xpos[sid], atol=POSE_TOL)
        np.testing.assert_allclose(rotation, data.site_xmat[sid].reshape(3, 3), atol=POSE_TOL)


def test_tcp_jacobian_and_velocity_agree(mj, kin) -> None:
    model, data = mj
    sid = _site(model, TCP_SITE)
    jac_pos, jac_rot = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    twist_local = np.zeros(6)
    for q, dq in _random_states(kin, seed=1):
        _mj_set(model, data, q, dq)
        kin.update(q, dq)
        mujoco.mj_jacSite(model, data, jac_pos, jac_rot, sid)
        expected = np.vstack([jac_pos, jac_rot])[:, :ARM_DOF]
        np.testing.assert_allclose(kin.tcp_jacobian(), expected, atol=JACOBIAN_TOL)
        # mj_objectVelocity with flg_local=0 returns [w; v] in world axes at the site origin.
        mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_SITE, sid, twist_local, 0)
        np.testing.assert_allclose(kin.tcp_velocity(), np.r_[twist_local[3:], twist_local[:3]],
                                   atol=JACOBIAN_TOL)
        np.testing.assert_allclose(kin.frame_jacobian(TCP_SITE), expected, atol=JACOBIAN_TOL)


def test_mass_matrix_agrees(mj, kin) -> None:
    model, data = mj
    full = np.zeros((model.nv, model.nv))
    for q, dq in _random_states(kin, seed=2):
        _mj_set(model, data, q, dq)
        kin.update(q, dq)
        mujoco.mj_fullM(model, data, full)
        mass = kin.mass_matrix()
        np.testing.assert_allclose(mass, full[:ARM_DOF, :ARM_DOF], atol=MASS_TOL)
        np.testing.assert_allclose(mass, mass.T, atol=0.0)
        assert np.linalg.eigvalsh(mass).min() > 0.0


def test_gravity_and_coriolis_agree(mj, kin) -> None:
    """g(q) is what MuJoCo's gravcomp cancels; C(q, dq) dq + g(q) is MuJoCo's bias force."""
    model, data = mj
    for q, dq in _random_states(kin, seed=3):
        _mj_set(model, data, q, dq)
        kin.update(q, dq)
        np.testing.assert_allclose(kin.gravity_torque(), data.qfrc_gravcomp[:ARM_DOF], atol=TORQUE_TOL)
        np.testing.assert_allclose(kin.coriolis_torque() + kin.gravity_torque(),
                                   data.qfrc_bias[:ARM_DOF], atol=TORQUE_TOL)


def test_coriolis_vanishes_at_rest_and_scales_quadratically(kin) -> None:
    q = HOME_POSTURE + 0.3
    dq = np.linspace(-1.0, 1.0, ARM_DOF)
    kin.update(q)
    assert np.allclose(kin.coriolis_torque(), 0.0)
    kin.update(q, dq)
    slow = kin.coriolis_torque().copy()
    kin.update(q, 2.0 * dq)
    np.testing.assert_allclose(kin.coriolis_torque(), 4.0 * slow, rtol=1e-9, atol=1e-12)


def test_home_posture_points_the_tool_down(kin) -> None:
    kin.update(HOME_POSTURE)
    position, rotation = kin.tcp_pose()
    assert rotation[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.999  # approach axis (tcp z) points down
    assert 0.25 < position[0] < 0.6 and abs(position[1]) < 1e-6 and position[2] > 0.2
    ft_position, ft_rotation = kin.frame_pose(FT_SITE)
    # The F/T frame sits on the flange, up the approach axis from the TCP.
    np.testing.assert_allclose(ft_rotation, rotation, atol=1e-12)
    assert np.dot(position - ft_position, rotation[:, 2]) == pytest.approx(0.1234, abs=1e-9)


def test_accessors_are_read_only(kin) -> None:
    kin.update(HOME_POSTURE)
    with pytest.raises(ValueError):
        kin.tcp_jacobian()[0, 0] = 1.0
    with pytest.raises(ValueError):
        kin.mass_matrix()[0, 0] = 1.0


def test_wrong_joint_layout_is_refused() -> None:
    full = pin.buildModelFromMJCF(str(robot_mjcf_path()))
    with pytest.raises(ValueError, match="joint"):
        ArmKinematics(full)  # fingers not locked: 9 joints
