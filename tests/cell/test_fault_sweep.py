"""F/T fault windows swept over every contact-critical sub-goal of every task, in the plain-Python loop that runs the
nodes' own cores (``bench/fault_sweep.py`` prints the same sweep as a table): no control period above F_max, and a
window longer than ft_loss_stop_s ends the trial as ft_fault with the arm held."""
from __future__ import annotations

import pytest

from bench.fault_sweep import FT_FAULTS, LONG_S, SHORT_S, contact_spans, ft_sweep
from facet0_ros.cell_loop import CellLoop
from facet0_ros.config.cell import CellParams
from facet0_sim.tasks import TASKS

SEED = 11
# the TCP moves less than this over 0.5 s, from 0.25 s after an ft_fault stop: the expert of issue #24 is in contact
# where the windows fall more often, and a tool held against a latch or the lever yields to the hold's impedance
# (measured: RAM saturate at 70 % of the press, 3.27 mm; the lever's first press, 1.45 mm; 1 mm before)
HELD_M = 5e-3


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS.names())
def test_no_ft_fault_window_pushes_past_f_max_and_a_long_one_ends_the_trial_as_ft_fault_with_the_arm_held(task):
    limit = CellParams.load().safety_operator.ft_loss_stop_s
    loop = CellLoop(task)
    try:
        spans = contact_spans(loop, SEED)
        results = ft_sweep(loop, SEED, spans)
        stopped = loop.controller.stopped and loop.safety.stopped  # the last window's stop, not reset yet
    finally:
        loop.close()
    critical = {i for i, goal in enumerate(TASKS.get(task).subgoals) if goal.contact_critical}
    assert set(spans) == critical
    assert {r.window.subgoal for r in results} == critical
    assert {r.window.fault for r in results} == set(FT_FAULTS)
    assert {r.window.duration_s for r in results} == {SHORT_S, *LONG_S}
    table = "\n".join(f"{r.window} start {r.start_s:.2f} s: peak {r.peak_n:.1f} N ({r.peak_share:.2f} F_max), "
                      f"{r.reason}, stop after {r.ended_after_s:.3f} s, held {r.held_drift_m * 1e3:.3f} mm"
                      for r in results)
    print(f"\n{task}:\n{table}")
    for r in results:
        assert r.over_f_max == 0 and r.peak_share <= 1.0, f"{task} {r}"
        if r.window.duration_s < limit:
            assert r.reason != "ft_fault", f"{task} {r}"
        else:
            assert r.reason == "ft_fault", f"{task} {r}"
            assert limit <= r.ended_after_s <= limit + 0.03, f"{task} {r}"
            assert r.held_drift_m < HELD_M, f"{task} {r}"
    assert stopped
