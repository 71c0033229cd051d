"""Contract tests of the task registry and every fixture inside the real cell (paper's task table)."""
from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from facet0_sim.cell import Cell
from facet0_sim.fixtures import make_fixture
from facet0_sim.tasks import DEFAULT_PARAMS, TASKS
from facet0_sim.tasks.params import FixtureParams

# The paper's task table: chain, clearance (mm), F_max per sub-goal (N).
TABLE = {
    "ram": (("pick", "hold", "align", "place", "press"), 0.18, (70, 70, 70, 70, 70)),
    "cpu": (("pick", "hold", "rotate", "align", "place", "push", "press"), 0.10, (35, 35, 35, 8, 8, 35, 35)),
    "disk": (("pick", "hold", "align", "place"), 0.30, (20, 20, 20, 20)),
    "gpu": (("pick", "rotate", "align", "place", "press"), 0.18, (55, 55, 55, 55, 55)),
    "lever": (("press", "press"), 0.10, (60, 60)),
}
NAMES = tuple(TABLE)


def test_registry_holds_the_five_tasks_and_suggests_on_a_typo() -> None:
    assert TASKS.names() == NAMES
    with pytest.raises(KeyError, match="did you mean 'ram'"):
        TASKS.get("rma")
    with pytest.raises(KeyError, match="did you mean 'gpu'"):
        make_fixture("gpuu")


def test_suite_has_23_subgoals_14_contact_critical() -> None:
    goals = [g for name in NAMES for g in TASKS.get(name).subgoals]
    assert len(goals) == 23
    assert sum(g.contact_critical for g in goals) == 14


@pytest.mark.parametrize("name", NAMES)
def test_chain_clearance_and_limits_match_the_table(name: str) -> None:
    verbs, clearance, f_max = TABLE[name]
    spec = TASKS.get(name)
    assert tuple(g.verb for g in spec.subgoals) == verbs
    assert spec.clearance_mm == clearance
    assert tuple(g.f_max for g in spec.subgoals) == f_max
    fixture = make_fixture(name)
    assert fixture.layout.slot.clearance_y * 1e3 == pytest.approx(clearance)
    for goal in spec.subgoals:
        assert goal.instruction
        if goal.contact_critical:
            assert "z" in goal.force_axes and goal.task_frame != "world"
            assert 0.0 < goal.force_setpoint[2] < 0.8 * goal.f_max  # a modest push into the slot
            assert all(goal.force_setpoint[i] == 0.0 for i in (0, 1))  # lateral compliance at 0 N
        else:
            assert goal.force_axes == ()


@pytest.mark.parametrize("name", NAMES)
def test_press_setpoints_click_their_stage_and_not_the_next(name: str) -> None:
    """A push/press setpoint exceeds its latch thresholds but stays below the next stage's."""
    fixture = make_fixture(name)
    thresholds = fixture.params.latch_thresholds
    pressing = [g for g in fixture.spec.subgoals if g.verb in ("push", "press")]
    for k, (goal, group) in enumerate(zip(pressing, fixture.layout.latch_groups)):
        assert all(goal.force_setpoint[2] > thresholds[i] for i in group)
        if k + 1 < len(pressing):
            assert all(goal.force_setpoint[2] < thresholds[i] for i in fixture.layout.latch_groups[k + 1])


@pytest.fixture(scope="module", params=NAMES)
def cell(request: pytest.FixtureRequest) -> Cell:
    return Cell(fixture=make_fixture(request.param))


def test_named_elements_exist(cell: Cell) -> None:
    fx, model = cell.fixture, cell.model
    obj = mujoco.mjtObj
    assert mujoco.mj_name2id(model, obj.mjOBJ_BODY, fx.part_body) >= 0
    assert mujoco.mj_name2id(model, obj.mjOBJ_SITE, fx.slot_site) >= 0
    for joint in fx.latch_joints + ((fx.lever_joint,) if fx.lever_joint else ()):
        assert mujoco.mj_name2id(model, obj.mjOBJ_JOINT, joint) >= 0
    for goal in fx.spec.subgoals:
        if goal.task_frame != "world":
            assert mujoco.mj_name2id(model, obj.mjOBJ_SITE, goal.task_frame) >= 0


def test_reset_is_deterministic_per_seed(cell: Cell) -> None:
    fx = cell.fixture
    cell.reset(7)
    first = (cell.data.qpos.copy(), fx.slot_frame(cell.data)[0])
    cell.reset(8)
    other = cell.data.qpos.copy()
    cell.reset(7)
    np.testing.assert_array_equal(cell.data.qpos, first[0])
    np.testing.assert_array_equal(fx.slot_frame(cell.data)[0], first[1])
    assert not np.array_equal(other, first[0])


def test_part_lands_at_the_feeder_within_the_noise(cell: Cell) -> None:
    fx = cell.fixture
    feeder = cell.model.site("feeder").pos
    for seed in range(5):
        cell.reset(seed)
        cell.step(100)  # settles on the tray or in the socket
        p, r = fx.part_pose(cell.data)
        if fx.layout.part_starts_seated:
            assert fx.insertion_depth(cell.data) == pytest.approx(fx.full_depth, abs=1e-4)
            continue
        assert np.all(np.abs(p[:2] - feeder[:2]) <= fx.params.feeder_noise_xy + 1e-5)
        assert p[2] == pytest.approx(feeder[2], abs=1e-4)
        yaw = math.atan2(r[1, 0], r[0, 0])
        assert abs(yaw - fx.layout.feeder_yaw) <= fx.params.feeder_noise_yaw + 1e-4
        assert fx.latches_clicked(cell.data) == (False,) * fx.layout.n_stages


def test_readouts_are_finite_and_consistent_at_the_goal(cell: Cell) -> None:
    fx, data = cell.fixture, cell.data
    cell.reset(3)
    p_goal, r_goal = fx.part_goal_pose(data)
    fx.set_part_pose(cell.model, data, p_goal, r_goal)
    assert fx.insertion_depth(data) == pytest.approx(fx.full_depth)
    lateral, yaw = fx.lateral_error(data)
    assert lateral == pytest.approx(0.0, abs=1e-9) and yaw == pytest.approx(0.0, abs=1e-9)
    values = [*fx.slot_frame(data), *fx.part_pose(data), *fx.grasp_pose_on_part, fx.contact_wrench(cell.model, data)]
    values += [a for pose in fx.press_points(data) for a in pose]
    assert all(np.all(np.isfinite(v)) for v in values)
    assert len(fx.press_points(data)) == fx.layout.n_stages
    for _, r_press in fx.press_points(data):
        assert r_press[:, 2] @ np.array([0.0, 0.0, -1.0]) > 0.99  # press points approach from above
    p_tcp = p_goal + r_goal @ fx.grasp_pose_on_part[0]
    assert p_tcp[2] > p_goal[2] + fx.layout.part.height  # the grasp is on the tab, above the board


def test_threshold_at_or_above_f_max_margin_is_refused() -> None:
    base = DEFAULT_PARAMS.get("ram")
    with pytest.raises(ValueError, match=r"latch_thresholds\[1\] = 60.0 N must be below 80 % of F_max 70.0"):
        make_fixture("ram", base.with_overrides({"latch_thresholds": (35.0, 60.0)}))
    with pytest.raises(ValueError, match=r"FixtureParams.part_mass = -1.0 out of range"):
        FixtureParams(part_mass=-1.0)
    with pytest.raises(KeyError, match="did you mean 'part_mass'"):
        base.with_overrides({"part_mas": 0.1})


def test_unseen_module_from_a_parameter_file(tmp_path) -> None:
    path = tmp_path / "unseen_ram.yaml"
    path.write_text("part_mass: 0.08\nlatch_stiffness: 60000.0\nlatch_thresholds: [45.0, 45.0]\n")
    fixture = make_fixture("ram", path)
    assert fixture.params.latch_thresholds == (45.0, 45.0)
    cell = Cell(fixture=fixture)
    part = cell.model.body(fixture.part_body).id
    assert cell.model.body_subtreemass[part] == pytest.approx(0.08)
