"""The cell: timing checks, gravity compensation, torque response, grasp weld, determinism, contact stiffness."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from sim_helpers import (
    PEG_HALF_SIZE,
    PEG_MASS,
    PegFixture,
    joint_pd_torque,
    run_pd,
    tcp_ik,
)

from facet0_sim.cell import (
    CHASSIS_BODY,
    FEEDER_POSITION,
    Cell,
    CellConfig,
    compose_cell_mjcf,
)
from facet0_sim.fixtures.contract import FixtureMJCF
from facet0_sim.robot import ARM_DOF, ARM_TORQUE_LIMITS, HOME_POSTURE

GRAVITY = 9.81
PRESS_FORCE = 70.0  # N, the RAM task's F_max
# Stated bound on the steady penetration of a 50 g part pressed at 70 N onto the chassis (measured
# 0.7 µm with the default contact model; the task clearances are 100-300 µm).
PENETRATION_BOUND = 10e-6  # m


def _peg_state(cell: Cell) -> slice:
    start = cell.fixture.peg_qpos
    return slice(start, start + 7)


def _place_peg(cell: Cell, position: np.ndarray) -> None:
    cell.data.qpos[_peg_state(cell)] = (*position, 1.0, 0.0, 0.0, 0.0)
    cell.data.qvel[cell.fixture.peg_dof:cell.fixture.peg_dof + 6] = 0.0
    mujoco.mj_forward(cell.model, cell.data)


def _peg_in_hand(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    hand_position, hand_rotation = cell.body_pose("hand")
    peg_position, peg_rotation = cell.body_pose("peg")
    return hand_rotation.T @ (peg_position - hand_position), hand_rotation.T @ peg_rotation


def test_control_period_must_be_whole_timesteps() -> None:
    with pytest.raises(ValueError, match="control_period.*whole number"):
        CellConfig(timestep=0.001, control_period=0.0045)
    with pytest.raises(ValueError, match="contact_timeconst"):
        CellConfig(timestep=0.0025, contact_timeconst=0.003)  # below 2 timesteps: unstable
    config = CellConfig(timestep=0.001, control_period=0.005)
    assert config.substeps == 5
    cell = Cell(CellConfig(timestep=0.0005, control_period=0.004, contact_timeconst=0.002))
    assert cell.substeps == 8 and cell.model.opt.timestep == 0.0005


def test_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match=r"chassis_yaw_range = 2.0 rad out of range"):
        CellConfig(chassis_yaw_range=2.0)
    with pytest.raises(ValueError, match="camera_width"):
        CellConfig(camera_width=4)


def test_unknown_fixture_section_is_refused() -> None:
    with pytest.raises(ValueError, match="worldbody"):
        compose_cell_mjcf(CellConfig(), FixtureMJCF(chassis="", sections={"worldbody": ""}))


def test_zero_torque_arm_stays_put_only_with_gravity_compensation() -> None:
    cell = Cell(CellConfig())
    cell.step(2000)  # 2 s, zero torque
    held = np.abs(cell.true_arm_joint_positions() - HOME_POSTURE).max()
    cell.model.body_gravcomp[:] = 0.0
    cell.reset(0)
    cell.step(500)
    dropped = np.abs(cell.true_arm_joint_positions() - HOME_POSTURE).max()
    assert held < 1e-6
    assert dropped > 0.05  # without its compensation the arm falls within half a second


@pytest.mark.parametrize("joint", range(ARM_DOF))
def test_joint_torque_moves_that_joint_as_M_inverse_predicts(joint: int, kinematics) -> None:
    cell = Cell(CellConfig())
    torque = np.zeros(ARM_DOF)
    torque[joint] = 1.0  # N·m
    duration = 0.02  # s, short: the response is still q - q0 = ½ M⁻¹ τ t²
    cell.set_arm_torque(torque)
    cell.step(round(duration / cell.config.timestep))
    moved = cell.true_arm_joint_positions() - HOME_POSTURE
    kinematics.update(HOME_POSTURE)
    predicted = 0.5 * np.linalg.solve(kinematics.mass_matrix(), torque) * duration**2
    assert moved[joint] > 0.0
    # Joint damping (0.2-0.5 N·m·s/rad) removes a little; 15 % covers it.
    np.testing.assert_allclose(moved[joint], predicted[joint], rtol=0.15)


def test_torque_is_clipped_and_bad_torque_refused() -> None:
    cell = Cell(CellConfig())
    cell.set_arm_torque(np.full(ARM_DOF, 1000.0))
    np.testing.assert_allclose(cell.arm_applied_torque(), ARM_TORQUE_LIMITS)
    with pytest.raises(ValueError, match="finite"):
        cell.set_arm_torque(np.full(ARM_DOF, np.nan))


def test_wrist_wrench_at_rest_is_the_tool_weight() -> None:
    cell = Cell(CellConfig())
    _, sensor_rotation = cell.site_pose("ft_site")
    weight = sensor_rotation.T @ np.array([0.0, 0.0, -cell.tool_mass() * GRAVITY])
    wrench = cell.wrist_wrench()
    np.testing.assert_allclose(wrench[:3], weight, atol=1e-6)
    np.testing.assert_allclose(wrench[3:], np.cross(cell.tool_com(), weight), atol=1e-6)
    assert 0.8 < cell.tool_mass() < 1.0  # sensor tool side + Panda hand + fingers
    assert wrench[2] > 0.0  # tool hanging down: the load pulls along +z (out of the flange)


def _pick_peg(cell: Cell, kinematics) -> tuple[np.ndarray, np.ndarray]:
    """Close on the peg at the feeder and lift it 8 cm; returns (grasp, lifted) joint targets."""
    peg = cell.body_pose("peg")[0]
    lifted = tcp_ik(kinematics, peg + [0.0, 0.0, 0.08], HOME_POSTURE)
    grasp = tcp_ik(kinematics, peg, lifted)
    cell.set_arm_configuration(grasp, opening=1.0)
    cell.set_gripper_opening(0.0)
    run_pd(cell, grasp, 1.0)  # 1 s: the fingers close at 0.05 m/s
    assert cell.is_grasping() and cell.grasped_body() == "peg"
    run_pd(cell, lifted, 1.5)
    return grasp, lifted


def test_grasp_weld_holds_part_against_gravity_and_releases_on_open(peg_cell: Cell, kinematics) -> None:
    cell = peg_cell
    resting_load = cell.wrist_wrench()[2]
    _, lifted = _pick_peg(cell, kinematics)
    assert cell.body_pose("peg")[0][2] > FEEDER_POSITION[2] + PEG_HALF_SIZE[2] + 0.07
    assert abs(cell.gripper_width() - 2 * PEG_HALF_SIZE[1]) < 2e-4  # fingers on the peg faces
    in_hand = _peg_in_hand(cell)
    run_pd(cell, lifted, 1.0)
    np.testing.assert_allclose(_peg_in_hand(cell)[0], in_hand[0], atol=1e-5)  # no slip: < 10 µm
    np.testing.assert_allclose(_peg_in_hand(cell)[1], in_hand[1], atol=1e-4)
    # The sensor carries the held peg's weight (tool pointing down: along +z).
    assert cell.wrist_wrench()[2] - resting_load == pytest.approx(PEG_MASS * GRAVITY, rel=0.05)

    with pytest.raises(RuntimeError, match="holding 'peg'"):
        cell.set_arm_configuration(HOME_POSTURE)

    cell.set_gripper_opening(1.0)
    run_pd(cell, lifted, 0.6)
    assert not cell.is_grasping() and cell.grasped_body() is None
    assert cell.body_pose("peg")[0][2] == pytest.approx(FEEDER_POSITION[2] + PEG_HALF_SIZE[2], abs=1e-3)


def test_closing_on_nothing_grasps_nothing(peg_cell: Cell) -> None:
    peg_cell.set_gripper_opening(0.0)
    peg_cell.step(1000)
    assert not peg_cell.is_grasping()
    assert peg_cell.gripper_width() < 1e-3


def _rollout(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    cell = Cell(CellConfig(), PegFixture())
    cell.reset(seed)
    joints, wrenches = [], []
    for k in range(100):
        cell.set_arm_torque(np.sin(0.05 * k + np.arange(ARM_DOF)) * [4, 4, 4, 4, 1, 1, 1])
        cell.step(cell.substeps)
        joints.append(cell.arm_joint_positions())
        sample = cell.ft_sample()
        wrenches.append(np.r_[sample.force, sample.torque])
    return np.array(joints), np.array(wrenches), cell.body_pose(CHASSIS_BODY)[0]


def test_same_seed_same_trajectory_different_seed_different_chassis() -> None:
    joints_a, wrenches_a, chassis_a = _rollout(seed=11)
    joints_b, wrenches_b, chassis_b = _rollout(seed=11)
    _, _, chassis_c = _rollout(seed=12)
    np.testing.assert_array_equal(joints_a, joints_b)
    np.testing.assert_array_equal(wrenches_a, wrenches_b)
    np.testing.assert_array_equal(chassis_a, chassis_b)
    assert np.abs(chassis_a - chassis_c).max() > 1e-5


def test_chassis_pose_is_drawn_within_the_configured_ranges() -> None:
    config = CellConfig(chassis_xy_range=0.004, chassis_yaw_range=0.05)
    cell = Cell(config)
    offsets = []
    for seed in range(30):
        cell.reset(seed)
        position, rotation = cell.body_pose(CHASSIS_BODY)
        yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
        offsets.append([*(position - config.chassis_position), yaw])
        assert rotation[2, 2] == pytest.approx(1.0)  # yaw only: the plate stays flat
    offsets = np.array(offsets)
    assert np.all(np.abs(offsets[:, :2]) <= 0.004) and np.all(np.abs(offsets[:, 3]) <= 0.05)
    assert np.all(offsets[:, 2] == 0.0)
    assert offsets[:, 0].std() > 0.001 and offsets[:, 3].std() > 0.01  # actually spread


def _press_penetration(config: CellConfig) -> float:
    """m, steady penetration of the 50 g peg pressed at 70 N onto the chassis plate."""
    cell = Cell(config, PegFixture())
    chassis = cell.body_pose(CHASSIS_BODY)[0]
    _place_peg(cell, chassis + [-0.06, 0.05, PEG_HALF_SIZE[2]])
    peg = cell.model.body("peg").id
    cell.data.xfrc_applied[peg, 2] = -PRESS_FORCE
    cell.step(300)
    plate = cell.model.geom("chassis_plate").id
    geoms = cell.data.contact.geom[: cell.data.ncon]
    on_plate = np.any(geoms == plate, axis=1)
    assert on_plate.any()
    return float(-cell.data.contact.dist[: cell.data.ncon][on_plate].min())


def test_penetration_under_70N_press_is_far_below_the_clearances() -> None:
    stiff = _press_penetration(CellConfig())
    soft = _press_penetration(CellConfig(contact_impedance=(0.99, 0.995, 0.001)))
    assert 0.0 < stiff < PENETRATION_BOUND
    assert soft > 5.0 * stiff  # the less stiff setting sinks in further under the same force


def test_fixture_passive_forces_act_every_step() -> None:
    hovering = Cell(CellConfig(), PegFixture(hover_force=PEG_MASS * GRAVITY))
    falling = Cell(CellConfig(), PegFixture())
    for cell in (hovering, falling):
        _place_peg(cell, np.array([0.3, 0.3, 0.3]))
        cell.step(200)  # 0.2 s: free fall drops 0.196 m, still above the table
    assert hovering.body_pose("peg")[0][2] == pytest.approx(0.3, abs=1e-6)
    assert falling.body_pose("peg")[0][2] == pytest.approx(0.3 - 0.5 * GRAVITY * 0.2**2, abs=2e-3)


def test_joint_pd_helper_tracks_a_target(kinematics) -> None:
    """The joint-space PD the bench and these tests use reaches a target 5 cm below home."""
    cell = Cell(CellConfig())
    start = cell.tcp_pose()[0]
    target = tcp_ik(kinematics, start - [0.0, 0.0, 0.05], HOME_POSTURE)
    run_pd(cell, target, 1.5)
    np.testing.assert_allclose(cell.tcp_pose()[0], start - [0.0, 0.0, 0.05], atol=5e-4)
    assert np.abs(joint_pd_torque(cell, target)).max() < 1.0
