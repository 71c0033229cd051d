"""The plain-Python loop: the nodes' cores, the configured backends at the nodes' rates, and the scripted expert
completing every task through them on a small seeded set."""
from __future__ import annotations

import math

import numpy as np
import pytest
from policy_doubles import FakeEntryPoint

from facet0_policy.interface import BackendEntry, BackendRegistry, PolicyObservation
from facet0_ros.cell_loop import CellLoop, LoopConfig
from facet0_ros.config.cell import CellParams
from facet0_ros.policy_backend import ScriptedBackend
from facet0_sim.expert import ExpertConfig
from facet0_sim.tasks import TASKS

SEEDS = (0, 7)


@pytest.fixture(scope="module", params=TASKS.names())
def loop(request: pytest.FixtureRequest):
    trial_loop = CellLoop(request.param)
    yield trial_loop
    trial_loop.close()


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_the_expert_completes_the_chain_without_violation(loop: CellLoop, seed: int) -> None:
    report = loop.run_trial(seed)
    result = report.result
    assert [s.completed for s in report.subgoals] == [True] * len(loop.spec.subgoals)
    assert result.success and not result.violation
    assert result.peak_force <= loop.spec.f_max
    assert math.isfinite(result.cycle_time) and result.cycle_time < loop.config.max_trial_time
    if loop.spec.name != "lever":  # the lever task has no insertion, hence no placement error
        clearance_mm = loop.spec.clearance_mm
        assert result.placement_error_mm < clearance_mm  # the part entered within its clearance


def test_the_same_seed_gives_the_same_trajectory() -> None:
    def joints(seed: int) -> np.ndarray:
        trial = CellLoop("disk", LoopConfig(max_trial_time=1.5))
        try:
            trial.run_trial(seed)
            return trial.cell.arm_joint_positions()
        finally:
            trial.close()

    np.testing.assert_array_equal(joints(3), joints(3))
    assert not np.array_equal(joints(3), joints(4))


def test_a_trial_that_runs_out_of_time_fails_without_completing() -> None:
    trial = CellLoop("ram", LoopConfig(max_trial_time=2.0))
    try:
        report = trial.run_trial(0)
    finally:
        trial.close()
    assert not report.result.success and math.isnan(report.result.cycle_time)
    assert report.record.reason == "timeout"
    # the supervisor's timeout check runs at its check_rate_hz: the trial ends within one check period
    assert 2.0 < report.sim_time <= 2.0 + 1.0 / trial.params.task_supervisor.check_rate_hz + 1e-6
    assert not report.subgoals[-1].completed


def test_loop_config_rejects_a_trial_limit_out_of_range_naming_it() -> None:
    with pytest.raises(ValueError, match=r"LoopConfig.max_trial_time = 0.5 s out of range \[1, 600\]"):
        LoopConfig(max_trial_time=0.5)


class SpyBackend(ScriptedBackend):
    """The scripted backend, recording the time of each call and whether it was given a coarse chunk."""

    calls: list[tuple[float, bool]]

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        SpyBackend.calls.append((observation.time_s, observation.coarse_chunk is not None))
        return super().infer(observation)


def test_the_loop_runs_the_configured_backend_in_both_slots_at_the_nodes_rates() -> None:
    SpyBackend.calls = []
    registry = BackendRegistry(entry_points=[FakeEntryPoint("spy", BackendEntry(SpyBackend, privileged=True))])
    params = CellParams.load().for_task("ram", coarse_policy="spy", refinement_expert="spy")
    loop = CellLoop("ram", LoopConfig(max_trial_time=24.0), params=params, backends=registry)
    try:
        report = loop.run_trial(0)
    finally:
        loop.close()
    coarse = np.array([t for t, refining in SpyBackend.calls if not refining])
    refined = np.array([t for t, refining in SpyBackend.calls if refining])
    # the coarse slot decides at coarse_policy.rate_hz (10 Hz) from the first view on
    np.testing.assert_allclose(np.diff(coarse), 1.0 / params.coarse_policy.rate_hz, atol=1e-6)
    assert coarse.size >= 24.0 * params.coarse_policy.rate_hz - 2
    # the refinement slot infers only on contact-critical sub-goals, at refinement_expert.rate_hz, given the
    # coarse chunk advanced to now; elsewhere it passes the coarse chunk through
    assert refined.size > 0
    np.testing.assert_allclose(np.min(np.diff(refined)), 1.0 / params.refinement_expert.rate_hz, atol=1e-6)
    assert report.holds["coarse_policy"] <= 1 and report.subgoals[0].completed


def test_expert_config_rejects_out_of_range_values_naming_the_field() -> None:
    with pytest.raises(ValueError, match=r"ExpertConfig.guarded_speed = 0.5 out of range \[0.0001, 0.1\]"):
        ExpertConfig(guarded_speed=0.5)


def test_the_refinement_slots_expert_first_asked_at_the_align_completes_it() -> None:
    """The refinement slot's scripted expert is first asked on the first contact-critical sub-goal; it must
    take the same reference wrist orientation as the coarse slot's (RAM seed 90 stalled in the align)."""
    trial = CellLoop("ram", LoopConfig(max_trial_time=34.0))
    try:
        report = trial.run_trial(90)
    finally:
        trial.close()
    assert [s.completed for s in report.subgoals[:3]] == [True, True, True], report.subgoals
