"""The scripted expert completes every task through safety and control, on a small seeded set."""
from __future__ import annotations

import math

import numpy as np
import pytest

from facet0_ros.cell_loop import CellLoop, LoopConfig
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
    assert report.sim_time == pytest.approx(2.0, abs=0.01)
    assert not report.subgoals[-1].completed


def test_loop_config_rejects_a_decision_period_off_the_control_grid() -> None:
    with pytest.raises(ValueError, match="decision_period"):
        LoopConfig(decision_period=0.052)


def test_expert_config_rejects_out_of_range_values_naming_the_field() -> None:
    with pytest.raises(ValueError, match=r"ExpertConfig.guarded_speed = 0.5 out of range \[0.0001, 0.1\]"):
        ExpertConfig(guarded_speed=0.5)
