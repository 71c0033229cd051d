"""The judge's completion, phase and violation logic on constructed sim states."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from facet0_sim.fixtures import make_fixture
from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.fixtures.frames import lever_point_on_chassis
from facet0_sim.fixtures.standalone import standalone_mjcf
from facet0_sim.judge import Judge, JudgeConfig

HOLDER = '<body name="holder" mocap="true" pos="0 0 0.5"/>'


def _setup(name: str) -> tuple[AssemblyFixture, mujoco.MjModel, mujoco.MjData, Judge]:
    fixture = make_fixture(name)
    weld = f'<equality><weld name="grasp" body1="holder" body2="{fixture.part_body}" active="false"/></equality>'
    xml = standalone_mjcf(fixture.mjcf(), HOLDER).replace("</mujoco>", weld + "</mujoco>")
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    fixture.reset(model, data, np.random.default_rng(1))
    return fixture, model, data, Judge(fixture.spec, fixture)


def _at_slot(fixture: AssemblyFixture, model, data, depth: float, lateral: float = 0.0) -> None:
    p_slot, r_slot = fixture.slot_frame(data)
    fixture.set_part_pose(model, data, p_slot + r_slot[:, 2] * depth + r_slot[:, 1] * lateral,
                          fixture.part_goal_pose(data)[1])


def test_pick_needs_a_grasp_and_a_lift() -> None:
    fixture, model, data, judge = _setup("ram")
    p, r = fixture.feeder_pose
    fixture.set_part_pose(model, data, p + np.array([0.0, 0.0, 0.03]), r)
    assert not judge.step(model, data, 0, 0.0).subgoal_complete  # up, but nobody holds it
    data.eq_active[0] = 1
    assert judge.step(model, data, 0, 0.005).subgoal_complete
    fixture.set_part_pose(model, data, p + np.array([0.0, 0.0, 0.005]), r)
    judge.reset()
    assert not judge.step(model, data, 0, 0.0).subgoal_complete  # held but only 5 mm up


def test_hold_needs_the_part_steady_for_the_hold_duration() -> None:
    fixture, model, data, judge = _setup("ram")
    data.eq_active[0] = 1
    _at_slot(fixture, model, data, -0.05)
    duration = judge.config.hold_duration
    assert not judge.step(model, data, 1, 0.0).subgoal_complete
    assert not judge.step(model, data, 1, 0.5 * duration).subgoal_complete
    assert judge.step(model, data, 1, 1.01 * duration).subgoal_complete


def test_rotate_completes_within_the_yaw_tolerance() -> None:
    fixture, model, data, judge = _setup("gpu")
    data.eq_active[0] = 1
    p_slot, r_slot = fixture.slot_frame(data)
    r_goal = fixture.part_goal_pose(data)[1]
    for yaw, done in ((math.radians(10.0), False), (math.radians(1.0), True), (math.pi + 0.01, True)):
        c, s = math.cos(yaw), math.sin(yaw)
        r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ r_goal
        fixture.set_part_pose(model, data, p_slot - r_slot[:, 2] * 0.05, r)
        judge.reset()
        assert judge.step(model, data, 1, 0.0).subgoal_complete is done


@pytest.mark.parametrize("depth, lateral, done, phase", [
    (-0.003, 0.0, True, "align"),      # hovering at the entrance, on the axis
    (-0.003, 0.002, False, "align"),   # 2 mm off: outside the capture radius
    (-0.03, 0.0, False, "approach"),   # still far above
])
def test_align_capture_tolerance_and_phase(depth: float, lateral: float, done: bool, phase: str) -> None:
    fixture, model, data, judge = _setup("ram")
    _at_slot(fixture, model, data, depth, lateral)
    step = judge.step(model, data, 2, 0.0)
    assert step.subgoal_complete is done and step.phase == phase


def test_place_is_insert_then_seat_and_records_the_placement_error() -> None:
    fixture, model, data, judge = _setup("ram")
    _at_slot(fixture, model, data, 0.5 * fixture.place_depth, 0.00004)
    step = judge.step(model, data, 3, 0.0)
    assert step.phase == "insert" and not step.subgoal_complete
    _at_slot(fixture, model, data, fixture.place_depth)
    step = judge.step(model, data, 3, 0.005)
    assert step.phase == "seat" and step.subgoal_complete
    assert judge.result().placement_error_mm == pytest.approx(0.04, abs=1e-6)


def test_press_completes_only_when_its_latches_clicked() -> None:
    fixture, model, data, judge = _setup("ram")
    _at_slot(fixture, model, data, fixture.place_depth)
    mujoco.mj_step(model, data)
    assert not judge.step(model, data, 4, 0.0).subgoal_complete
    fixture._stages[:] = (1, 0)  # one end clicked
    assert not judge.step(model, data, 4, 0.005).subgoal_complete
    fixture._stages[:] = (1, 1)
    step = judge.step(model, data, 4, 0.01)
    assert step.subgoal_complete and step.phase == "fasten"
    assert judge.step(model, data, 5, 0.015).phase == "retreat"


def _press_lever(fixture, model, data, force: float, steps: int = 500) -> None:
    lever = model.body(f"{fixture.layout.name}_lever").id
    for k in range(steps):
        fixture.apply_passive_forces(model, data)
        point = fixture.chassis_pose(data)[0] + lever_point_on_chassis(
            fixture.layout.lever, fixture.latch_positions(data)[-1]
        )
        f = np.array([0.0, 0.0, -force * min(1.0, k / 200)])
        data.xfrc_applied[lever, :3] = f
        data.xfrc_applied[lever, 3:] = np.cross(point - data.xipos[lever], f)
        mujoco.mj_step(model, data)
    data.xfrc_applied[lever] = 0.0


def test_lever_trial_succeeds_in_order_and_a_force_above_f_max_is_a_violation() -> None:
    fixture, model, data, judge = _setup("lever")
    index = 0
    for force in (30.0, 45.0):  # the sub-goals' setpoints
        _press_lever(fixture, model, data, force)
        step = judge.step(model, data, index, data.time)
        assert step.subgoal_complete and step.phase == "fasten"
        index += 1
    result = judge.result()
    assert result.success and not result.violation and result.subgoals_completed == 2
    assert result.cycle_time == pytest.approx(data.time - 0.5, abs=1e-9)

    judge.reset()  # the same chain, but crushing the seated CPU into its socket at 1.5 F_max
    part = model.body(fixture.part_body).id
    data.xfrc_applied[part, :3] = (0.0, 0.0, -1.5 * fixture.spec.f_max)
    for _ in range(50):
        fixture.apply_passive_forces(model, data)
        mujoco.mj_step(model, data)
    data.xfrc_applied[part] = 0.0
    step = judge.step(model, data, 1, data.time)
    assert step.violation and step.normalized_force > 1.0
    judge.step(model, data, 2, data.time)
    assert not judge.result().success and judge.result().violation


def test_off_axis_force_is_the_lateral_part_in_the_task_frame() -> None:
    fixture, model, data, judge = _setup("disk")
    _at_slot(fixture, model, data, fixture.full_depth)
    part = model.body(fixture.part_body).id
    r_slot = fixture.slot_frame(data)[1]
    force = r_slot[:, 1] * 10.0 + r_slot[:, 2] * 5.0  # 10 N sideways, 5 N down, at mid-engagement
    for _ in range(600):
        point = fixture.part_pose(data)[0] - r_slot[:, 2] * 0.5 * fixture.full_depth
        data.xfrc_applied[part] = np.r_[force, np.cross(point - data.xipos[part], force)]
        mujoco.mj_step(model, data)
    step = judge.step(model, data, 3, data.time)
    assert step.off_axis_force == pytest.approx(10.0, rel=0.15)  # wall + floor friction share it
    assert step.contact_force > step.off_axis_force
    assert judge.result().peak_off_axis_force == pytest.approx(step.off_axis_force)


def test_judge_config_is_validated() -> None:
    with pytest.raises(ValueError, match=r"JudgeConfig.capture_radius = -1.0 out of range"):
        JudgeConfig(capture_radius=-1.0)
