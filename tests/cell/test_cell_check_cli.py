"""``facet0 cell check``: arguments (``--policy`` too), the table, the JSON output and stopping its workers."""
from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import time

import pytest
from policy_doubles import FakeEntryPoint

from facet0_policy import interface, presets
from facet0_policy.interface import BackendRegistry
from facet0_policy.presets import resolve_policy
from facet0_ros.commands import cli, workers
from facet0_ros.commands.cell_check import TaskSummary, format_table, summarise
from facet0_ros.policy_backend import SCRIPTED
from facet0_sim.tasks.params import load_fixture_params
from facet0_sim.tasks.ram import DEFAULT_PARAMS
from msg_schemas.share import params_dir


def _report(seed: int, success: bool, verbs: tuple[str, ...], completed: int, reason: str = "") -> dict:
    return {"seed": seed, "reason": reason or ("complete" if success else "timeout"),
            "result": {"success": success, "violation": not success, "peak_off_axis_force": 3.0 + seed,
                       "placement_error_mm": 0.01 * (seed + 1), "cycle_time": 10.0 + seed if success else math.nan},
            "subgoals": [{"verb": v, "completed": i < completed} for i, v in enumerate(verbs)]}


def test_summary_aggregates_trials_per_task() -> None:
    verbs = ("press", "press")
    summary = summarise("lever", [_report(0, True, verbs, 2), _report(1, False, verbs, 1)], resolve_policy("scripted"))
    assert summary.success_rate == 0.5 and summary.violation_rate == 0.5
    assert summary.successes == 1 and summary.success_ci95 == pytest.approx((0.0945, 0.9055), abs=1e-4)
    assert (summary.policy, summary.checkpoint, summary.refinement_checkpoint) == ("scripted", "", "")
    assert summary.peak_off_axis_force == 4.0
    assert summary.placement_error_mm == pytest.approx(0.015)
    assert summary.cycle_time == 10.0  # successful trials only
    assert summary.subgoal_success == {"0:press": 1.0, "1:press": 0.5}
    table = format_table([summary])
    assert "lever" in table and "50% [9-91]" in table and "press 100% press 50%" in table
    assert table.splitlines()[0] == "policy scripted"
    assert summary.ft_fault_rate == 0.0 and table.splitlines()[-1] == "lever: not complete: seed 1: timeout"


def test_a_trial_ended_on_a_lost_ft_wrench_is_its_own_column_and_named_per_trial() -> None:
    verbs = ("press", "press")
    reports = [_report(0, True, verbs, 2), _report(1, False, verbs, 0, reason="ft_fault")]
    summary = summarise("lever", reports, resolve_policy("scripted"))
    assert summary.ft_fault_rate == 0.5 and summary.ended == ("seed 1: ft_fault",)
    table = format_table([summary])
    assert "ft faults" in table.splitlines()[1] and table.splitlines()[-1] == "lever: not complete: seed 1: ft_fault"


def test_the_table_names_an_aliased_policy_and_its_checkpoints(tmp_path, monkeypatch) -> None:
    for name in ("align_coarse", "align_refine"):
        (tmp_path / name).mkdir()
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: tmp_path)
    summary = summarise("ram", [_report(0, True, ("pick",), 1)], resolve_policy("learned"))
    assert summary.policy == "learned -> align" and summary.checkpoint == str(tmp_path / "align_coarse")
    assert format_table([summary]).splitlines()[0] == (
        f"policy learned -> align (coarse checkpoint {tmp_path / 'align_coarse'}, "
        f"refinement checkpoint {tmp_path / 'align_refine'})")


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


@pytest.fixture
def no_trials(monkeypatch) -> None:
    """Any trial (a worker job, the sim built in it) fails the test."""
    def refuse(*args, **kwargs):
        raise AssertionError("a trial ran")
    monkeypatch.setattr(workers, "run_jobs", refuse)


@pytest.mark.parametrize("argv, message", [
    (["--policy", "bogus"], r"argument --policy: unknown policy 'bogus' \(known: align, .*learned, .*scripted, "
                            r"state\)"),
    (["--policy", "algin"], r"did you mean 'align'\?"),
    (["--policy", "align"], r"facet0 cell check: error: policy 'align', coarse slot: checkpoint 'align_coarse' "
                            r"not found.*make train"),
    (["--policy", "scripted", "--checkpoint", "/"], r"the coarse slot's backend 'scripted' takes no checkpoint"),
])
def test_a_bad_policy_fails_naming_it_before_any_trial_runs(argv, message, capsys, no_trials, tmp_path,
                                                             monkeypatch) -> None:
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: tmp_path)  # nothing shipped
    try:
        code = cli.main(["cell", "check", "--task", "ram", *argv])
    except SystemExit as stop:  # argparse refuses an unknown name itself
        code = stop.code
    assert code == 2
    assert re.search(message, capsys.readouterr().err)


def test_a_policy_whose_backend_is_not_installed_fails_naming_the_backend(capsys, no_trials, tmp_path,
                                                                           monkeypatch) -> None:
    for name in ("align_coarse", "align_refine"):
        (tmp_path / name).mkdir()
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: tmp_path)
    only_scripted = BackendRegistry(entry_points=[FakeEntryPoint("scripted", SCRIPTED)])
    monkeypatch.setattr(interface, "default_backends", lambda: only_scripted)  # whatever this venv has installed
    assert cli.main(["cell", "check", "--policy", "learned"]) == 2
    assert re.search(r"policy 'learned -> align': the coarse slot's backend 'flow' is not registered "
                     r"\(registered: .*scripted", capsys.readouterr().err)


def test_an_unseen_part_file_is_checked_before_any_trial_and_loads_on_the_tasks_defaults(capsys, no_trials,
                                                                                          tmp_path) -> None:
    assert cli.main(["cell", "check", "--fixture-params", str(tmp_path / "nope.yaml")]) == 2
    err = capsys.readouterr().err
    assert "--fixture-params" in err and "no such file" in err
    unseen = load_fixture_params(params_dir() / "adapt" / "ram_unseen.yaml", DEFAULT_PARAMS)
    assert unseen.part_mass != DEFAULT_PARAMS.part_mass and unseen.latch_thresholds != DEFAULT_PARAMS.latch_thresholds
    assert unseen.part_friction != DEFAULT_PARAMS.part_friction
    assert unseen.latch_stiffness != DEFAULT_PARAMS.latch_stiffness


def test_json_output_is_one_object_per_task_naming_the_policy(capsys) -> None:
    assert cli.main(["cell", "check", "--task", "lever", "--trials", "1", "--seed", "2", "--policy", "scripted",
                     "--json"]) == 0
    lines = [line for line in capsys.readouterr().out.splitlines() if line.strip()]
    assert len(lines) == 1
    fields = json.loads(lines[0])
    assert (fields["policy"], fields["checkpoint"], fields["refinement_checkpoint"]) == ("scripted", "", "")
    summary = TaskSummary(**fields)
    assert summary.task == "lever" and summary.trials == 1
    assert summary.success_rate == 1.0 and summary.violation_rate == 0.0
    assert fields["success_ci95"] == pytest.approx([0.2065, 1.0], abs=1e-4)  # Wilson, 1 of 1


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
    process = subprocess.Popen([sys.executable, "-m", "facet0_ros.commands.cli", "cell", "check", "--task", "disk",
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
