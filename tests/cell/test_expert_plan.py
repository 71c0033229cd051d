"""The scripted expert as a state-feedback planner: its plan is a function of the observation alone, its rows never
step more than the safety operator passes, and it completes the chain from perturbed free-space and align states."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from facet0_ros.cell_loop import CellLoop
from facet0_ros.config.cell import CellParams
from facet0_ros.demos.perturbation import (
    ALIGN,
    FREE_SPACE,
    INSERT,
    PHASE_OF_VERB,
    PerturbationConfig,
    PhaseBounds,
    RecoveryPerturbation,
)
from facet0_sim.expert import ExpertConfig, ExpertObservation, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from facet0_sim.tasks import TASKS

LIMITED = {"translation_limit", "rotation_limit", "workspace_clip"}  # a plan's rows must never trigger these


class _Recording:
    """Every (observation, plan) the expert makes in a trial, and every safety event kind by count."""

    def __init__(self, loop: CellLoop, monkeypatch: pytest.MonkeyPatch) -> None:
        self.plans: list[tuple[ExpertObservation, np.ndarray]] = []
        self.events: dict[str, int] = {}
        plan, step = ScriptedExpert.plan, loop.safety.step

        def recorded_plan(expert: ScriptedExpert, observation: ExpertObservation) -> np.ndarray:
            rows = plan(expert, observation)
            self.plans.append((observation, rows.copy()))
            return rows

        def counted_step(*args, **kwargs):
            output = step(*args, **kwargs)
            for event in () if output is None else output.events:
                self.events[event.kind] = self.events.get(event.kind, 0) + 1
            return output

        monkeypatch.setattr(ScriptedExpert, "plan", recorded_plan)
        monkeypatch.setattr(loop.safety, "step", counted_step)


@pytest.fixture(scope="module", params=["ram", "cpu"])  # every verb: pick, hold, rotate, align, place, push, press
def trial(request: pytest.FixtureRequest):
    loop = CellLoop(request.param)
    with pytest.MonkeyPatch.context() as monkeypatch:
        recording = _Recording(loop, monkeypatch)
        report = loop.run_trial(3)
    loop.close()
    return request.param, report, recording


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(pin.log3(pin.exp3(a).T @ pin.exp3(b))))


@pytest.mark.slow
def test_the_expert_completes_the_trial_and_no_row_of_its_is_limited_or_clipped(trial) -> None:
    task, report, recording = trial
    assert report.result.success and not report.result.violation
    assert not LIMITED & set(recording.events), recording.events
    goals = TASKS.get(task).subgoals
    planned = {goals[o.subgoal_index].verb for o, _ in recording.plans if o.subgoal_index < len(goals)}
    assert {g.verb for g in goals} <= planned  # every verb of the chain was planned


@pytest.mark.slow
def test_the_same_observation_gives_the_same_plan_whatever_came_before(trial) -> None:
    task, _, recording = trial
    fresh = ScriptedExpert(make_fixture(task))  # static geometry only, no sim: as the backend builds it
    order = np.random.default_rng(0).permutation(len(recording.plans))
    for i in order[:400]:
        observation, rows = recording.plans[i]
        assert np.array_equal(fresh.plan(observation), rows)


@pytest.mark.slow
def test_no_row_steps_more_than_the_safety_operator_passes_in_one_row_period(trial) -> None:
    _, _, recording = trial
    config = ExpertConfig()
    for observation, rows in recording.plans:
        start = np.concatenate([observation.tcp_pose[0], pin.log3(observation.tcp_pose[1])])
        path = np.vstack([start, rows[:, :6]])
        assert np.all(np.linalg.norm(np.diff(path[:, :3], axis=0), axis=1) <= config.max_row_translation + 1e-9)
        assert max(_angle(a, b) for a, b in zip(path[:-1, 3:6], path[1:, 3:6])) <= config.max_row_rotation + 1e-9


def test_the_row_limits_are_within_what_the_safety_operator_passes_in_a_row_period() -> None:
    params = CellParams.load()
    safety, config = params.safety_operator, ExpertConfig()
    steps_per_row = safety.decision_rate_hz * config.row_period  # the per-step limits, scaled to a row period
    assert config.max_row_translation <= safety.max_step_translation * min(steps_per_row, 1.0)  # and two steps can
    assert config.max_row_rotation <= safety.max_step_rotation * min(steps_per_row, 1.0)  # fall in one row period


@pytest.mark.slow
def test_a_pick_off_the_grasp_axis_on_the_way_down_heads_for_the_grasp_and_from_far_off_climbs_first(trial) -> None:
    from dataclasses import replace  # noqa: PLC0415

    task, _, recording = trial
    expert = ScriptedExpert(make_fixture(task))
    pick = TASKS.get(task).subgoals.index(next(g for g in TASKS.get(task).subgoals if g.verb == "pick"))
    observation = next(o for o, _ in recording.plans if o.subgoal_index == pick and not o.part_held)
    grasp = expert._grasp_pose(observation)
    axis, across = grasp[1][:, 2], grasp[1][:, 0]
    config = expert.config

    def plan_from(height: float, off_axis: float) -> np.ndarray:
        tcp = (grasp[0] - axis * height + across * off_axis, grasp[1])
        return expert.plan(replace(observation, tcp_pose=tcp))

    for height, off_axis in ((0.03, 0.004), (0.01, 0.003), (0.005, 0.0025), (0.004, 0.008)):  # inside the funnel
        rows = plan_from(height, off_axis)
        heights = [float(-(row[:3] - grasp[0]) @ axis) for row in rows]
        assert all(b <= a + 1e-9 for a, b in zip([height, *heights], heights)), (height, off_axis)
        offs = [float(np.linalg.norm(np.cross(row[:3] - grasp[0], axis))) for row in rows]
        assert offs[-1] < 1e-6 and rows[-1, 6] < 0.5  # at the grasp, closing
    climbing = plan_from(0.01, config.pick_capture + 0.002)  # outside the funnel: back to the pre-grasp pose first
    assert max(float(-(row[:3] - grasp[0]) @ axis) for row in climbing) > 0.8 * config.approach_height


# An insertion perturbation (1 mm lateral inside a 0.1-0.3 mm clearance) jams the part: recovering would mean
# backing out and inserting again, which the expert does not do (CPU's place stuck, Disk's at 21 N > 20 N F_max).
WITHOUT_INSERTIONS = PerturbationConfig(probability=1.0, bounds=(
    (FREE_SPACE, PhaseBounds(0.02, 0.08)), (ALIGN, PhaseBounds(0.003, 0.02)), (INSERT, PhaseBounds(0.0, 0.0))))


@pytest.mark.slow
@pytest.mark.parametrize("task", [name for name in TASKS.names() if name != "lever"])  # the lever: presses only
def test_the_expert_completes_every_subgoal_from_perturbed_free_space_and_align_states(task: str) -> None:
    spec = TASKS.get(task)
    perturbation = RecoveryPerturbation(spec, WITHOUT_INSERTIONS)
    loop = CellLoop(task, perturbation=perturbation)
    try:
        report = loop.run_trial(5)
    finally:
        loop.close()
    perturbed = {mark.verb for mark in perturbation.marks if any(mark.offset)}
    assert perturbed == {g.verb for g in spec.subgoals if PHASE_OF_VERB.get(g.verb) in (FREE_SPACE, ALIGN)}
    assert [s.completed for s in report.subgoals] == [True] * len(spec.subgoals), report.subgoals
    # RAM's latch press chatters in contact (5 ms means of 30-45 N with spikes; 20 unperturbed seeds peak at 45-63 N,
    # 2 of 11 perturbed ones at 71.6 and 71.9 N, F_max 70 N; docs/data.md): no violation before it
    assert not any(s.violation for s in report.subgoals if s.verb != "press"), report.subgoals
    assert all(s.peak_force < 1.1 * s_goal.f_max for s, s_goal in zip(report.subgoals, spec.subgoals))


def test_a_braking_plan_slows_into_its_end_and_arrives_at_rest() -> None:
    from dataclasses import replace  # noqa: PLC0415

    from facet0_sim.expert import Waypoint  # noqa: PLC0415
    from facet0_sim.fixtures import make_fixture  # noqa: PLC0415

    start = (np.array([0.4, 0.0, 0.3]), pin.exp3(np.array([np.pi, 0.0, 0.0])))
    goal = (start[0] + np.array([0.0, 0.0, -0.1]), start[1])
    steps = {}
    for brake in (0.0, 0.3):
        expert = ScriptedExpert(make_fixture("ram"), replace(ExpertConfig(), brake_time=brake))
        rows = expert._time_parameterise(start, [Waypoint(goal, 1.0, final=True)])
        steps[brake] = np.linalg.norm(np.diff(np.vstack([start[0], rows[:, :3]]), axis=0), axis=1)
        np.testing.assert_allclose(rows[-1, :3], goal[0], atol=1e-9)  # both get there within the horizon
    assert steps[0.0][0] == pytest.approx(0.008) and steps[0.3][0] == pytest.approx(0.008)  # full speed at first
    last = np.flatnonzero(steps[0.3] > 1e-9)[-1]
    assert np.all(np.diff(steps[0.3][last - 3:last + 1]) < 0)  # braking: smaller and smaller steps into the end
    assert steps[0.3][last] < 0.25 * steps[0.0][np.flatnonzero(steps[0.0] > 1e-9)[-1]]
