"""``facet0 cell check``: arguments, the table, the JSON output and stopping its workers."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time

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


def _children(pid: int) -> list[int]:
    """The live processes whose parent is ``pid`` (from /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="utf-8") as stat:
                    fields = stat.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry))
    return found


def test_sigterm_stops_the_worker_processes_too() -> None:
    """``kill`` of a check running in worker processes leaves none of them running (they were orphaned)."""
    process = subprocess.Popen([sys.executable, "-m", "facet0_ros.cli", "cell", "check", "--task", "disk",
                                "--trials", "8", "--jobs", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(_children(process.pid)) < 3 and time.monotonic() < deadline:  # 2 workers + the resource tracker
            time.sleep(0.2)
        workers = _children(process.pid)
        assert len(workers) >= 2
        time.sleep(1.0)  # into the trials
        process.send_signal(signal.SIGTERM)
        assert process.wait(timeout=60) == 130
    finally:
        process.kill()
    deadline = time.monotonic() + 10
    while any(os.path.exists(f"/proc/{pid}") for pid in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(os.path.exists(f"/proc/{pid}") for pid in workers)
