"""Device backends on a real Cell: protocol conformance, torque and gripper commands, sample shapes and units."""
from __future__ import annotations

import numpy as np
import pytest

from facet0_sim.cell import Cell
from facet0_sim.devices.inprocess import (
    InProcessArm,
    InProcessCameras,
    InProcessFTSensor,
    InProcessGripper,
    in_process_devices,
)
from facet0_sim.devices.interfaces import (
    ArmDevice,
    ArmState,
    CameraDevice,
    FTSensorDevice,
    GripperDevice,
    GripperState,
    WrenchSample,
)
from facet0_sim.devices.shm.clients import (
    ShmArm,
    ShmCameras,
    ShmFTSensor,
    ShmGripper,
    attach_cell_devices,
)
from facet0_sim.devices.shm.server import ShmCellServer
from facet0_sim.robot import ARM_TORQUE_LIMITS, GRIPPER_MAX_WIDTH

PROTOCOLS = (ArmDevice, GripperDevice, FTSensorDevice, CameraDevice)



def _run(cell: Cell, seconds: float) -> None:
    cell.step(round(seconds / cell.model.opt.timestep))


def test_every_backend_class_satisfies_its_protocol(fresh_cell: Cell) -> None:
    in_process = (InProcessArm, InProcessGripper, InProcessFTSensor, InProcessCameras)
    for device_type, protocol in zip(in_process, PROTOCOLS):
        assert isinstance(device_type(fresh_cell), protocol)
    with ShmCellServer(fresh_cell) as server:
        for device_type, protocol in zip((ShmArm, ShmGripper, ShmFTSensor, ShmCameras), PROTOCOLS):
            with device_type(server.name) as device:
                assert isinstance(device, protocol)
    assert not isinstance(InProcessFTSensor(fresh_cell), ArmDevice)  # the check tells the protocols apart


def _joint1_displacement(cell: Cell, torque: float) -> float:
    """Joint 1 (the vertical base axis, unloaded by gravity) after 0.2 s of ``torque`` N·m from rest."""
    cell.reset(seed=0)
    arm = InProcessArm(cell)
    start = arm.read_state().position[0]
    arm.write_torque(np.array([torque, 0, 0, 0, 0, 0, 0]))
    _run(cell, 0.2)
    return arm.read_state().position[0] - start


def test_a_torque_written_reaches_the_arm(fresh_cell: Cell) -> None:
    arm = InProcessArm(fresh_cell)
    torque = np.array([2.0, -1.0, 0.5, 0.0, 0.3, -0.2, 0.1])
    arm.write_torque(torque)
    fresh_cell.step(1)
    np.testing.assert_allclose(arm.read_state().effort, torque)
    # the device clips to the arm's limits and reports what it applied
    arm.write_torque(2 * np.asarray(ARM_TORQUE_LIMITS))
    fresh_cell.step(1)
    np.testing.assert_allclose(arm.read_state().effort, ARM_TORQUE_LIMITS)
    small, large = _joint1_displacement(fresh_cell, 1.0), _joint1_displacement(fresh_cell, 4.0)
    assert 0.0 < small < large
    assert _joint1_displacement(fresh_cell, -4.0) < 0.0


def test_malformed_commands_are_refused_and_change_nothing(fresh_cell: Cell) -> None:
    devices = in_process_devices(fresh_cell)
    devices.arm.write_torque(np.full(7, 0.5))
    for bad in (np.full(7, np.nan), np.zeros(6), [0, 0, 0, 0, 0, 0, np.inf]):
        with pytest.raises(ValueError, match="torque"):
            devices.arm.write_torque(bad)
    fresh_cell.step(1)
    np.testing.assert_allclose(devices.arm.read_state().effort, np.full(7, 0.5))
    for bad in (-0.1, 1.1, float("nan")):
        with pytest.raises(ValueError, match="opening"):
            devices.gripper.command(bad)


def test_states_have_the_documented_shapes_and_units(fresh_cell: Cell) -> None:
    devices = in_process_devices(fresh_cell)
    _run(fresh_cell, 0.05)
    arm = devices.arm.read_state()
    assert isinstance(arm, ArmState) and arm.stamp == pytest.approx(fresh_cell.time)
    for values in (arm.position, arm.velocity, arm.effort):
        assert values.shape == (7,) and values.dtype == np.float64 and np.all(np.isfinite(values))
    assert np.all(np.abs(arm.position) < 2 * np.pi)  # rad, not degrees
    gripper = devices.gripper.read_state()
    assert isinstance(gripper, GripperState) and isinstance(gripper.grasping, bool)
    assert 0.0 <= gripper.width <= GRIPPER_MAX_WIDTH * 1.01  # m
    assert gripper.opening == pytest.approx(gripper.width / GRIPPER_MAX_WIDTH, abs=0.05)
    wrench = devices.ft_sensor.read()
    assert isinstance(wrench, WrenchSample) and wrench.stamp == pytest.approx(fresh_cell.time)
    assert wrench.force.shape == (3,) and wrench.torque.shape == (3,)
    assert np.all(np.isfinite(wrench.force)) and np.all(np.isfinite(wrench.torque))
    # at rest the sensor carries the hand: about its weight, well inside the range, not saturated
    assert not wrench.saturated
    weight = fresh_cell.tool_mass() * 9.81  # N
    assert 0.5 * weight < np.linalg.norm(wrench.force) < 2.0 * weight + 3.0  # + up to 3 N of sensor bias
    frames = devices.cameras.read_frames()
    assert tuple(frames.images) == devices.cameras.view_names() == ("scene_left", "scene_right", "wrist")
    for image in frames.images.values():
        assert image.shape == (96, 96, 3) and image.dtype == np.uint8 and image.std() > 1.0


def test_the_gripper_closes_on_command(fresh_cell: Cell) -> None:
    gripper = InProcessGripper(fresh_cell)
    opened = gripper.read_state().width
    gripper.command(0.0)
    _run(fresh_cell, 0.5)
    closed = gripper.read_state()
    assert closed.width < 0.5 * opened and closed.opening < 0.5
    assert not closed.grasping  # nothing between the fingers


def test_shm_clients_see_what_the_in_process_devices_see(fresh_cell: Cell) -> None:
    local = in_process_devices(fresh_cell)
    with ShmCellServer(fresh_cell) as server, attach_cell_devices(server.name) as remote:
        remote.arm.write_torque(np.array([1.0, 0, 0, 0, 0, 0, 0]))
        remote.gripper.command(0.5)
        for _ in range(4):
            server.step()
        expected, seen = local.arm.read_state(), remote.arm.read_state()
        assert seen.stamp == expected.stamp == pytest.approx(fresh_cell.time)
        np.testing.assert_array_equal(seen.position, expected.position)
        np.testing.assert_array_equal(seen.effort, [1.0, 0, 0, 0, 0, 0, 0])
        assert remote.gripper.read_state() == local.gripper.read_state()
        assert remote.ft_sensor.read().stamp == fresh_cell.time
        assert remote.cameras.view_names() == local.cameras.view_names()
