"""ft_driver: core gating with plain numbers; the node with arm_driver on a real Cell: tare, gravity compensation,
contact."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from std_srvs.srv import Trigger

from facet0_ros.cores.ft_driver import FTDriverCore
from facet0_ros.nodes.arm_driver_node import ArmDriverNode
from facet0_ros.nodes.ft_driver_node import SCHEMA, FTDriverConfig, FTDriverNode
from facet0_ros.plumbing import topics
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.devices.interfaces import WrenchSample
from facet0_sim.robot import HOME_POSTURE, ArmKinematics
from msg_schemas.params import config_from_values, load_params_file

KINEMATICS = ArmKinematics.from_mjcf()
PARAMS = load_params_file(Path(__file__).resolve().parents[2] / "params" / "ft_driver.yaml", "ft_driver")


def sample(stamp: float, fz: float) -> WrenchSample:
    return WrenchSample(stamp, np.array([0.0, 0.0, fz]), np.zeros(3), False)


def test_core_yields_nothing_without_a_fresh_orientation() -> None:
    core = FTDriverCore(FTDriverConfig(joint_state_timeout_s=0.05, filter_kind="none"), KINEMATICS)
    assert core.step(sample(0.0, 1.0), now_s=0.0) is None and core.missing_orientation == 1
    core.update_joint_positions(HOME_POSTURE, now_s=0.0)
    result = core.step(sample(0.002, 1.0), now_s=0.01)
    assert result is not None and result.valid
    assert core.step(sample(0.002, 1.0), now_s=0.01) is None  # the device repeated the sample
    assert core.step(sample(0.004, 1.0), now_s=0.2) is None  # orientation 0.2 s old: stale
    assert core.step(sample(0.006, np.nan), now_s=0.0) is None and core.invalid_samples == 1


def test_a_saturated_or_nan_sample_is_missing_never_zero_force_and_counted() -> None:
    core = FTDriverCore(FTDriverConfig(filter_kind="none"), KINEMATICS)
    core.update_joint_positions(HOME_POSTURE, now_s=0.0)
    before = core.step(sample(0.005, 20.0), now_s=0.005)
    saturated = WrenchSample(0.010, np.array([0.0, 0.0, 580.0]), np.zeros(3), True)
    assert core.step(saturated, now_s=0.010) is None and core.saturated_samples == 1
    assert core.step(sample(0.015, np.nan), now_s=0.015) is None and core.invalid_samples == 1
    after = core.step(sample(0.020, 20.0), now_s=0.020)
    np.testing.assert_allclose(after.wrench, before.wrench)  # the saturated reading never entered the output


def test_a_stream_without_new_or_usable_samples_is_a_fault_after_stream_timeout_s() -> None:
    core = FTDriverCore(FTDriverConfig(filter_kind="none", stream_timeout_s=0.05), KINEMATICS)
    assert core.stream_fault(now_s=10.0) == ""  # not started: no fault to report yet
    core.update_joint_positions(HOME_POSTURE, now_s=0.0)
    core.step(sample(0.0, 1.0), now_s=0.0)
    assert core.stream_fault(now_s=0.05) == ""
    assert "stream stopped: no new sample for 0.06 s" in core.stream_fault(now_s=0.06)
    for k in range(1, 12):  # new samples keep coming, all NaN: 55 ms without a usable one
        core.update_joint_positions(HOME_POSTURE, now_s=k * 0.005)
        core.step(sample(k * 0.005, np.nan), now_s=k * 0.005)
    assert "no usable F/T sample" in core.stream_fault(now_s=0.055) and "invalid" in core.stream_fault(now_s=0.055)
    core.step(sample(0.06, 1.0), now_s=0.06)
    assert core.stream_fault(now_s=0.06) == ""


def test_params_file_matches_the_cell_tool(cell) -> None:
    config = config_from_values(FTDriverConfig, SCHEMA.validate(PARAMS))
    assert config.tool_mass == pytest.approx(cell.tool_mass(), abs=1e-3)
    assert np.allclose(config.tool_com, cell.tool_com(), atol=1e-4)


@pytest.fixture
def drivers(ros, cell):
    devices = in_process_devices(cell)
    arm = ros.add(ArmDriverNode(devices.arm, devices.gripper, KINEMATICS, context=ros.context))
    ft = ros.add(FTDriverNode(devices.ft_sensor, ArmKinematics.from_mjcf(), context=ros.context,
                              parameter_overrides=PARAMS))
    return arm, ft


def force(msg) -> np.ndarray:
    return np.array([msg.wrench.force.x, msg.wrench.force.y, msg.wrench.force.z])


def test_tared_wrench_is_near_zero_and_stays_so_when_the_wrist_turns(ros, cell, drivers, run_cell) -> None:
    _, ft = drivers
    wrenches = ros.collect("/ft/wrench")
    assert run_cell(ros, cell, 3.0, until=lambda: ft.core.tared and len(wrenches) > 20)
    tared_at = len(wrenches)  # what is in flight when the tare completes was published before it
    assert run_cell(ros, cell, 1.0, until=lambda: len(wrenches) > tared_at + 5)
    assert wrenches[-1].header.frame_id == "ft_sensor"
    assert np.linalg.norm(force(wrenches[-1])) < 0.3  # bias removed: the sensor's 1.1 N offset is gone
    raw_before = cell.ft_sample().force
    q = cell.arm_joint_positions().copy()
    q[5] += 0.6
    q[6] -= 0.8
    cell.set_arm_configuration(q)
    count = len(wrenches)
    assert run_cell(ros, cell, 2.0, until=lambda: len(wrenches) > count + 100)
    assert np.linalg.norm(cell.ft_sample().force - raw_before) > 3.0  # the tool's weight moved in the sensor
    assert np.linalg.norm(force(wrenches[-1])) < 0.3  # ... and gravity compensation removed it


def test_contact_force_appears_in_the_sensor_frame(ros, cell, drivers, run_cell) -> None:
    _, ft = drivers
    wrenches = ros.collect("/ft/wrench")
    assert run_cell(ros, cell, 3.0, until=lambda: ft.core.tared and wrenches)
    push_world = np.array([0.0, 0.0, 20.0])  # N, the environment pushes the hand up
    cell.data.xfrc_applied[cell.model.body("hand").id, :3] = push_world
    count = len(wrenches)
    assert run_cell(ros, cell, 1.0, until=lambda: len(wrenches) > count + 20)
    KINEMATICS.update(cell.arm_joint_positions())
    expected = KINEMATICS.frame_pose("ft_site")[1].T @ push_world
    measured = force(wrenches[-1])
    # The hand accelerates under the push, so part of it is inertial; direction and most of it show.
    assert measured @ expected / (np.linalg.norm(measured) * np.linalg.norm(expected)) > 0.95
    assert 0.5 * 20.0 < np.linalg.norm(measured) <= 20.5


def test_no_wrench_without_joint_states(ros, cell, run_cell) -> None:
    ft = ros.add(FTDriverNode(in_process_devices(cell).ft_sensor, KINEMATICS, context=ros.context,
                              parameter_overrides=PARAMS))
    wrenches = ros.collect("/ft/wrench")
    run_cell(ros, cell, 0.3)
    assert not wrenches and ft.core.missing_orientation > 10  # missing, never a zero force


def test_tare_service(ros, cell, drivers, run_cell) -> None:
    _, ft = drivers
    assert run_cell(ros, cell, 3.0, until=lambda: ft.core.tared)
    client = topics.create_client(ros.probe, "/ft_driver/tare")
    assert ros.spin_until(client.service_is_ready)
    future = client.call_async(Trigger.Request())
    assert ros.spin_until(future.done)
    assert future.result().success and ft.core.processor.taring
    assert run_cell(ros, cell, 2.0, until=lambda: not ft.core.processor.taring)
