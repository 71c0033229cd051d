"""``facet0 cell check``: arguments, the table and the JSON output."""
from __future__ import annotations

import json
import math

import pytest

from facet0_ros import cli
from facet0_ros.cell_check import TaskSummary, format_table, summarise


def _report(seed: int, success: bool, verbs: tuple[str, ...], completed: int) -> dict:
    return {"seed": seed,
            "result": {"success": success, "violation": not success, "peak_off_axis_force": 3.0 + seed,
                       "placement_error_mm": 0.01 * (seed + 1), "cycle_time": 10.0 + seed if success else math.nan},
            "subgoals": [{"verb": v, "completed": i < completed} for i, v in enumerate(verbs)]}


def test_summary_aggregates_trials_per_task() -> None:
    verbs = ("press", "press")
    summary = summarise("lever", [_report(0, True, verbs, 2), _report(1, False, verbs, 1)])
    assert summary.success_rate == 0.5 and summary.violation_rate == 0.5
    assert summary.peak_off_axis_force == 4.0
    assert summary.placement_error_mm == pytest.approx(0.015)
    assert summary.cycle_time == 10.0  # successful trials only
    assert summary.subgoal_success == {"0:press": 1.0, "1:press": 0.5}
    table = format_table([summary])
    assert "lever" in table and "50%" in table and "press 100% press 50%" in table


@pytest.mark.parametrize("argv, message", [
    (["cell", "check", "--task", "rma"], "did you mean 'ram'"),
    (["cell", "check", "--trials", "0"], "--trials = 0 out of range [1, 1000]"),
    (["cell", "check", "--seed", "-1"], "--seed = -1 out of range"),
])
def test_bad_arguments_exit_non_zero_naming_the_option(argv, message, capsys) -> None:
    try:
        code = cli.main(argv)
    except SystemExit as stop:  # argparse refuses out-of-range values itself
        code = stop.code
    assert code != 0
    assert message in capsys.readouterr().err


def test_json_output_is_one_object_per_task(capsys) -> None:
    assert cli.main(["cell", "check", "--task", "lever", "--trials", "1", "--seed", "2", "--json"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 1
    summary = TaskSummary(**json.loads(lines[0]))
    assert summary.task == "lever" and summary.trials == 1
    assert summary.success_rate == 1.0 and summary.violation_rate == 0.0
