"""Physical behaviour of the fixtures: latch detents, jamming under position control, penetration."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest

from facet0_sim.fixtures import make_fixture
from facet0_sim.fixtures.assembly import AssemblyFixture
from facet0_sim.fixtures.frames import lever_point_on_chassis, mat_to_quat
from facet0_sim.fixtures.standalone import standalone_mjcf
from facet0_sim.tasks import DEFAULT_PARAMS, TASKS
from facet0_sim.tasks.params import FixtureParams

RAMP_S = 0.2  # s, applied forces ramp up like a force-controlled push (no impact)
PUSHER = '<body name="pusher" mocap="true" pos="0 0 0.3"/>'


def _build(name: str, params: FixtureParams | None = None, pusher: bool = False
           ) -> tuple[AssemblyFixture, mujoco.MjModel, mujoco.MjData]:
    fixture = make_fixture(name, params)
    xml = standalone_mjcf(fixture.mjcf(), PUSHER if pusher else "")
    if pusher:  # a stiff weld to a mocap body: pure position control of the part
        weld = (f'<equality><weld name="position_control" body1="pusher" body2="{fixture.part_body}" '
                f'solref="0.002 1" solimp="0.9999 0.9999 0.001"/></equality>')
        xml = xml.replace("</mujoco>", weld + "</mujoco>")
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    fixture.reset(model, data, np.random.default_rng(0))
    return fixture, model, data


def _seat_on_latches(fixture: AssemblyFixture, model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Part in the slot at the place depth (resting on unclicked plungers)."""
    p_slot, r_slot = fixture.slot_frame(data)
    fixture.set_part_pose(model, data, p_slot + r_slot[:, 2] * fixture.place_depth, fixture.part_goal_pose(data)[1])


def _push(fixture: AssemblyFixture, model: mujoco.MjModel, data: mujoco.MjData, body: int,
          point_of, force: np.ndarray, duration: float = 0.5) -> None:
    """Apply ``force`` (ramped, N, world) at ``point_of(data)`` on ``body``, then release and settle."""
    steps = int(duration / model.opt.timestep)
    for k in range(steps + 200):
        fixture.apply_passive_forces(model, data)
        scale = min(1.0, k * model.opt.timestep / RAMP_S) if k < steps else 0.0
        f = force * scale
        data.xfrc_applied[body, :3] = f
        data.xfrc_applied[body, 3:] = np.cross(point_of(data) - data.xipos[body], f)
        mujoco.mj_step(model, data)
    data.xfrc_applied[body] = 0.0


def _press_latch(fixture, model, data, index: int, force: float) -> None:
    part = model.body(fixture.part_body).id
    _push(fixture, model, data, part, lambda d: fixture.press_points(d)[index][0], np.array([0.0, 0.0, -force]))


@pytest.mark.parametrize("name", ["ram", "gpu"])
def test_plunger_latch_clicks_only_above_its_threshold(name: str) -> None:
    fixture, model, data = _build(name)
    threshold = fixture.params.latch_thresholds[0]
    _seat_on_latches(fixture, model, data)
    _press_latch(fixture, model, data, 0, 0.7 * threshold)
    assert not fixture.latches_clicked(data)[0]
    assert fixture.insertion_depth(data) < fixture.place_depth + 0.5 * (fixture.full_depth - fixture.place_depth)
    _press_latch(fixture, model, data, 0, 1.3 * threshold)
    assert fixture.latches_clicked(data)[0]


def test_ram_latches_click_per_end_in_sequence_and_lock_the_module() -> None:
    fixture, model, data = _build("ram")
    _seat_on_latches(fixture, model, data)
    _press_latch(fixture, model, data, 0, 45.0)
    assert fixture.latches_clicked(data) == (True, False)  # the far end pivots on its own latch
    assert fixture.insertion_depth(data) < fixture.full_depth - 0.0005
    _press_latch(fixture, model, data, 1, 45.0)
    assert fixture.latches_clicked(data) == (True, True)
    assert fixture.insertion_depth(data) == pytest.approx(fixture.full_depth, abs=1e-4)
    part = model.body(fixture.part_body).id  # a 10 N pull is held back by the latch hooks
    _push(fixture, model, data, part, lambda d: d.xipos[part], np.array([0.0, 0.0, 10.0]), duration=0.3)
    assert fixture.insertion_depth(data) == pytest.approx(fixture.full_depth, abs=1e-3)


def test_stiffer_latch_deflects_less_under_the_same_force() -> None:
    deflections = []
    for stiffness in (2.5e4, 5.0e4):
        params = DEFAULT_PARAMS.get("ram").with_overrides({"latch_stiffness": stiffness})
        fixture, model, data = _build("ram", params)
        _seat_on_latches(fixture, model, data)
        part = model.body(fixture.part_body).id
        steps = int(0.4 / model.opt.timestep)
        for k in range(steps):  # hold 20 N at the module's centre, read the plungers under load
            fixture.apply_passive_forces(model, data)
            data.xfrc_applied[part, :3] = (0.0, 0.0, -20.0 * min(1.0, k * model.opt.timestep / RAMP_S))
            mujoco.mj_step(model, data)
        deflections.append(fixture.latch_positions(data).mean())
    assert deflections[1] < 0.6 * deflections[0]
    assert deflections[0] == pytest.approx(10.0 / 2.5e4, rel=0.15)  # 20 N over two plungers


@pytest.mark.parametrize("name", ["lever", "cpu"])
def test_lever_stages_click_in_sequence_at_their_thresholds(name: str) -> None:
    fixture, model, data = _build(name)
    first, second = fixture.params.latch_thresholds
    lever = model.body(f"{name}_lever").id
    hinge = fixture.layout.lever

    def press_point(d: mujoco.MjData) -> np.ndarray:
        return fixture.chassis_pose(d)[0] + lever_point_on_chassis(fixture.layout.lever, fixture.latch_positions(d)[-1])

    down = np.array([0.0, 0.0, -1.0])
    _push(fixture, model, data, lever, press_point, 0.8 * first * down)
    assert fixture.latches_clicked(data) == (False, False)
    _push(fixture, model, data, lever, press_point, 0.5 * (first + second) * down)
    assert fixture.latches_clicked(data) == (True, False)
    assert fixture.latch_positions(data)[-1] == pytest.approx(hinge.stage_angles[1], abs=np.radians(3.0))
    _push(fixture, model, data, lever, press_point, 1.25 * second * down)
    assert fixture.latches_clicked(data) == (True, True)
    assert fixture.latch_positions(data)[-1] == pytest.approx(hinge.open_angle, abs=np.radians(1.0))


def _install(fixture: AssemblyFixture, model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """The part at its installed pose with its plungers pressed home and clicked (no overlap to eject it)."""
    fixture.set_part_pose(model, data, *fixture.part_goal_pose(data))
    for i, plunger in enumerate(fixture.layout.plungers):
        data.qpos[fixture._joint_qpos[i]] = plunger.travel
        fixture._stages[i] = 1
    mujoco.mj_forward(model, data)


def _position_controlled_insertion(name: str, offset: float) -> tuple[float, float]:
    """Drive the part straight down the slot axis from 3 mm above the entrance, laterally offset
    by ``offset`` m along slot y, until the place depth or until the contact force exceeds the
    task's F_max; returns (insertion depth m, peak contact force N) at that point."""
    fixture, model, data = _build(name, pusher=True)
    p_slot, r_slot = fixture.slot_frame(data)
    r_part = fixture.part_goal_pose(data)[1]
    start = p_slot - r_slot[:, 2] * 0.003 + r_slot[:, 1] * offset
    fixture.set_part_pose(model, data, start, r_part)
    mocap = model.body_mocapid[model.body("pusher").id]
    data.mocap_pos[mocap], data.mocap_quat[mocap] = start, mat_to_quat(r_part)
    model.eq_data[0, :] = 0.0  # [anchor (3), relative pose (3 + 4), torquescale]: identity, rotation held
    model.eq_data[0, 6] = 1.0
    model.eq_data[0, 10] = 1.0
    travel, speed = 0.003 + fixture.place_depth, 0.02  # m, m/s
    peak = 0.0
    for k in range(int(travel / speed / model.opt.timestep)):
        data.mocap_pos[mocap] = start + r_slot[:, 2] * speed * (k + 1) * model.opt.timestep
        fixture.apply_passive_forces(model, data)
        mujoco.mj_step(model, data)
        peak = max(peak, float(np.linalg.norm(fixture.contact_wrench(model, data)[:3])))
        if peak > TASKS.get(name).f_max:
            break
    return fixture.insertion_depth(data), peak


@pytest.mark.parametrize("name", ["ram", "cpu", "disk", "gpu"])
def test_position_control_enters_aligned_and_jams_beyond_the_clearance(name: str) -> None:
    fixture = make_fixture(name)
    f_max = TASKS.get(name).f_max
    depth, peak = _position_controlled_insertion(name, 0.0)
    assert depth > fixture.place_depth - 2e-4
    assert peak < f_max  # aligned: it slides in (the last step only meets the latches/floor)
    depth, peak = _position_controlled_insertion(name, 2.0 * fixture.layout.slot.clearance_y)
    assert peak > f_max  # the stiff position loop drives the force past F_max ...
    assert depth < fixture.layout.slot.chamfer + 5e-4  # ... while the part is stuck on the lead-in


@pytest.mark.parametrize("name", ["ram", "cpu", "disk", "gpu"])
@pytest.mark.parametrize("axis", [1, 2], ids=["lateral", "axial"])
def test_penetration_at_f_max_stays_far_below_the_clearance(name: str, axis: int) -> None:
    fixture, model, data = _build(name)
    _install(fixture, model, data)
    r_slot = fixture.slot_frame(data)[1]
    part = model.body(fixture.part_body).id
    force = r_slot[:, axis] * TASKS.get(name).f_max

    def engaged_point(d: mujoco.MjData) -> np.ndarray:  # mid-way down the engaged length
        return d.qpos[fixture._part_qpos:fixture._part_qpos + 3] - r_slot[:, 2] * 0.5 * fixture.full_depth

    steps = int(0.4 / model.opt.timestep)
    for k in range(steps):
        fixture.apply_passive_forces(model, data)
        f = force * min(1.0, k * model.opt.timestep / RAMP_S)
        data.xfrc_applied[part, :3] = f
        data.xfrc_applied[part, 3:] = np.cross(engaged_point(data) - data.xipos[part], f)
        mujoco.mj_step(model, data)
    penetration = -min([0.0] + [c.dist for c in data.contact[:data.ncon]])
    assert np.linalg.norm(fixture.contact_wrench(model, data)[:3]) > 0.9 * TASKS.get(name).f_max
    assert penetration < 0.05 * fixture.layout.slot.clearance_y


def test_contact_wrench_is_what_the_part_applies_to_the_fixture() -> None:
    fixture, model, data = _build("disk")
    fixture.set_part_pose(model, data, *fixture.part_goal_pose(data))
    for _ in range(50):
        fixture.apply_passive_forces(model, data)
        mujoco.mj_step(model, data)
    weight = fixture.params.part_mass * 9.81
    np.testing.assert_allclose(fixture.contact_wrench(model, data)[:3], [0.0, 0.0, -weight], atol=1e-3)
    assert fixture.contact_count(data) > 0
