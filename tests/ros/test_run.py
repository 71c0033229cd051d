"""``facet0 run``: option validation, the results table and JSON, a lockstep run end to end."""
from __future__ import annotations

import io
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from facet0_policy import presets
from facet0_policy.presets import resolve_policy
from facet0_ros.commands.run import (
    CellFailure,
    ControllerFigures,
    RunOptions,
    TopicWatch,
    TrialOutcome,
    _run_trials,
    format_table,
    realtime_description,
    realtime_warning,
    release_stop,
    results_summary,
    run,
)
from facet0_ros.launch.launcher import load_cell_description
from msg_schemas.share import params_dir
from msg_schemas.wire import INSTRUCTION, SubgoalResult, SubgoalStats, TrialMetrics, TrialRecord


@pytest.mark.parametrize("argv, message", [
    (["--task", "rma"], "unknown task 'rma'.*did you mean 'ram'"),
    (["--task", "ram", "--trials", "0"], "--trials 0 out of range"),
    (["--task", "ram", "--mode", "fast"], "--mode 'fast' not one of"),
    (["--task", "ram", "--seed", "-3"], "--seed -3 out of range"),
    (["--task", "ram", "--policy", "bogus"], r"unknown policy 'bogus' \(known: align, .*scripted, state\)"),
    (["--task", "ram", "--policy", "scripted", "--checkpoint", "/"], "'scripted' takes no checkpoint"),
])
def test_bad_options_exit_non_zero_naming_the_option(argv, message):
    result = subprocess.run([sys.executable, "-m", "facet0_ros.commands.run", *argv], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 2
    assert __import__("re").search(message, result.stderr), result.stderr


def _outcome(success: bool, peak: float, cycle: float, reason: str = "timeout") -> TrialOutcome:
    goals = ("pick", "hold", "align", "place", "press")
    subgoals = tuple(SubgoalResult(v, success or i < 2, SubgoalStats(1.0 + i, 2.0 * i, peak if i == 4 else 0.5, False))
                     for i, v in enumerate(goals))
    metrics = TrialMetrics(success, False, 5 if success else 2, 60.0, peak, 0.05, cycle)
    return TrialOutcome(TrialRecord("ram", 1, 0, "complete" if success else reason, 14.0, metrics, subgoals),
                        ControllerFigures(0.012, 0.005, 0.0052, 3))


def test_results_summary_aggregates_per_subgoal_and_per_task():
    summary = results_summary(
        RunOptions(task="ram", trials=2), [_outcome(True, 4.0, 12.0), _outcome(False, 9.0, math.nan)]
    )
    task, subgoals = summary["task"], summary["subgoals"]
    assert task["success_rate"] == 0.5 and task["peak_off_axis_force_n"] == 9.0 and task["cycle_time_s"] == 12.0
    assert task["command_latency_p50_ms"] == pytest.approx(12.0) and task["control_deadline_misses"] == 6
    assert [s["success_rate"] for s in subgoals] == [1.0, 1.0, 0.5, 0.5, 0.5]
    assert subgoals[4]["peak_off_axis_force_n"] == 9.0 and subgoals[4]["mean_duration_s"] == 5.0
    assert (task["policy"], task["checkpoint"], task["refinement_checkpoint"]) == ("scripted", "", "")
    assert task["successes"] == 1 and task["success_ci95"] == pytest.approx([0.0945, 0.9055], abs=1e-4)
    table = format_table(summary)
    assert "press" in table and "50% [9-91]" in table and "5.00/5.20" in table
    assert table.splitlines()[1] == "policy scripted"
    assert task["ft_faults"] == 0 and "trial 1 (seed 0): timeout after 14.00 s, 2/5 sub-goals" in table
    json.dumps(summary, default=str)


def test_a_trial_ended_on_a_lost_ft_wrench_is_counted_and_named_per_trial():
    summary = results_summary(RunOptions(task="ram", trials=2),
                              [_outcome(True, 4.0, 12.0), _outcome(False, 1.0, math.nan, reason="ft_fault")])
    assert summary["task"]["ft_faults"] == 1 and summary["task"]["violations"] == 0
    assert [t["reason"] for t in summary["trials"]] == ["complete", "ft_fault"]
    table = format_table(summary)
    assert "ft faults" in table and "trial 1 (seed 0): ft_fault after 14.00 s, 2/5 sub-goals" in table


@pytest.mark.slow
def test_a_lockstep_run_writes_results_next_to_its_log_and_prints_json(tmp_path):
    out = io.StringIO()
    options = RunOptions(task="lever", trials=1, mode="lockstep", seed=4, record=True, trial_timeout_s=3.0,
                         runs_dir=tmp_path)
    assert run(options, json_output=True, stdout=out) == 0
    summary = json.loads(out.getvalue())
    assert summary["task"]["trials"] == 1 and summary["trials"][0]["seed"] == 4
    assert (summary["task"]["policy"], summary["task"]["checkpoint"]) == ("scripted", "")  # the default policy
    assert summary["trials"][0]["reason"] in ("complete", "timeout")
    (run_dir,) = tmp_path.iterdir()
    assert (run_dir / "results.txt").read_text().startswith("task lever (lockstep), 1 trial(s)")
    assert json.loads((run_dir / "results.json").read_text())["task"]["task"] == "lever"
    assert (run_dir / "bag_trial1" / "metadata.yaml").is_file()


def test_the_realtime_description_of_a_relative_run_dir_loads_from_any_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "runs" / "now").mkdir(parents=True)
    options = RunOptions(task="disk", trials=1, mode="realtime", seed=7)
    path = realtime_description(options, Path("runs/now"), params_dir() / "cell.yaml", "facet0_test_seg")
    cell = load_cell_description(path)  # raises if a params file path does not exist
    files = {node.name: Path(node.params_file) for node in cell.nodes}
    assert all(f.is_absolute() and f.exists() for f in files.values())
    sim = yaml.safe_load(files["cell_sim"].read_text())["cell_sim"]["ros__parameters"]
    assert (sim["task"], sim["base_seed"], sim["device_segment"]) == ("disk", 7, "facet0_test_seg")


@pytest.mark.parametrize("realtime_priority", [True, False])
def test_the_realtime_description_keeps_sched_fifo_for_the_control_chain_unless_asked_not_to(tmp_path,
                                                                                          realtime_priority):
    options = RunOptions(task="ram", mode="realtime", realtime_priority=realtime_priority)
    cell = load_cell_description(realtime_description(options, tmp_path, params_dir() / "cell.yaml", "seg"))
    priorities = {node.name: yaml.safe_load(Path(node.params_file).read_text())[node.name]["ros__parameters"]
                  .get("realtime_priority") for node in cell.nodes}
    declared = {name: p for name, p in priorities.items() if p is not None}
    assert set(declared) == {"cell_sim", "arm_driver", "ft_driver", "hybrid_controller"}
    if realtime_priority:
        assert declared == {"cell_sim": 60, "arm_driver": 70, "ft_driver": 70, "hybrid_controller": 70}
    else:
        assert set(declared.values()) == {0}


def test_a_realtime_run_whose_sim_fell_behind_the_wall_clock_says_so():
    def summary(mode: str, factor: float) -> dict:
        outcome = _outcome(True, 4.0, 12.0)
        outcome.controller.realtime_factor = factor
        return results_summary(RunOptions(task="ram", mode=mode), [outcome])

    assert "the sim ran at 0.62 x realtime" in realtime_warning(summary("realtime", 0.62))
    assert realtime_warning(summary("realtime", 0.99)) is None
    assert realtime_warning(summary("realtime", math.nan)) is None  # the sim never reported
    assert realtime_warning(summary("lockstep", 0.1)) is None  # sim time: the wall clock does not matter


def test_the_realtime_description_gives_the_policy_nodes_the_presets_backends_and_checkpoints(tmp_path, monkeypatch):
    shipped = tmp_path / "checkpoints"
    for name in ("align_coarse", "align_refine"):
        (shipped / name).mkdir(parents=True)
    monkeypatch.setattr(presets, "checkpoints_dir", lambda: shipped)
    mine = tmp_path / "mine"
    mine.mkdir()
    options = RunOptions(task="lever", mode="realtime", policy=resolve_policy("learned", checkpoint=str(mine)))
    (tmp_path / "run").mkdir()
    cell = load_cell_description(realtime_description(options, tmp_path / "run", params_dir() / "cell.yaml", "seg"))
    files = {node.name: Path(node.params_file) for node in cell.nodes}

    def params(node: str) -> dict:
        return yaml.safe_load(files[node].read_text())[node]["ros__parameters"]

    coarse, refinement = params("coarse_policy"), params("refinement_expert")
    assert (coarse["backend"], coarse["checkpoint"], coarse["task"]) == ("flow", str(mine), "lever")
    assert (refinement["backend"], refinement["checkpoint"]) == ("flow-refine", str(shipped / "align_refine"))
    shipped_rate = yaml.safe_load((params_dir() / "refinement_expert.yaml").read_text())
    assert refinement["rate_hz"] == shipped_rate["refinement_expert"]["ros__parameters"]["rate_hz"]  # the rest kept
    table = format_table(results_summary(options, [_outcome(True, 4.0, 12.0)]))
    assert f"policy learned -> align (coarse checkpoint {mine}, refinement checkpoint " in table


def test_the_topic_watch_counts_until_the_cell_is_up_then_unsubscribes(ros):
    import rclpy  # noqa: PLC0415 (ROS only in this module's ROS tests)
    from std_msgs.msg import String  # noqa: PLC0415 (ROS only in this module's ROS tests)

    node = ros.add(rclpy.create_node("watch_probe", context=ros.context))
    watch = TopicWatch(node, [INSTRUCTION])
    assert watch.silent() == [INSTRUCTION]
    assert ros.wait_for_subscribers(INSTRUCTION)
    ros.publish(INSTRUCTION, String(data="pick up the RAM and install it"))
    assert ros.spin_until(lambda: not watch.silent())
    subscribed = len(list(node.subscriptions))
    watch.close(node)
    assert len(list(node.subscriptions)) == subscribed - 1
    count = watch.counts[INSTRUCTION]
    ros.publish(INSTRUCTION, String(data="again"))
    ros.spin_for(0.3)
    assert watch.counts[INSTRUCTION] == count


class _SilentSecondStart:
    """A TrialClient double: the first start is answered and its trial ends with a result; the next is not."""

    def __init__(self, record: TrialRecord) -> None:
        self.results: list[TrialRecord] = []
        self.device_faults: dict[str, str] = {}
        self.stopped = False
        self._record, self._starts = record, 0

    def ready(self) -> bool:
        return True

    def start(self) -> None:
        self._starts += 1
        if self._starts == 1:
            self.results.append(self._record)

    def start_answered(self) -> bool:
        return self._starts == 1

    def start_error(self) -> None:
        return None

    def figures(self) -> ControllerFigures:
        return ControllerFigures()


class _FaultInSecondTrial(_SilentSecondStart):
    """Both starts are answered; in the second trial the camera driver reports a device fault, and no result comes."""

    def start(self) -> None:
        super().start()
        if self._starts == 2:
            self.device_faults["camera_driver"] = "RuntimeError: gladLoadGL error"

    def start_answered(self) -> bool:
        return True


def test_a_device_fault_ends_the_run_at_once_naming_the_node_with_the_trials_before_it():
    record = _outcome(True, 10.0, 14.0).record
    with pytest.raises(CellFailure, match="trial 2: camera_driver deactivated on a device fault: Runtime") as caught:
        # spin_until(predicate, s) -> predicate(): what the wait sees at once; without the fault it would time out
        _run_trials(_FaultInSecondTrial(record), 3, lambda predicate, seconds: predicate(), 400.0, None)
    assert caught.value.node == "camera_driver" and caught.value.trial == 2
    assert [o.record for o in caught.value.outcomes] == [record]


class _StoppedOnALostWrench:
    """A TrialClient double whose protective stop may be reset only at the third /safety/reset."""

    def __init__(self) -> None:
        self.stopped, self.resets = True, 0

    def reset_stop(self):
        self.resets += 1
        accepted = self.resets == 3
        self.stopped = not accepted
        reply = type("Reply", (), {"success": accepted, "message": "released" if accepted else "still missing"})
        return type("Future", (), {"done": lambda self: True, "result": lambda self: reply})()


def test_before_a_trial_a_latched_stop_is_reset_once_the_safety_operator_accepts_it():
    client = _StoppedOnALostWrench()
    release_stop(client, lambda predicate, seconds: predicate(), 2)
    assert client.resets == 3 and not client.stopped
    stuck = _StoppedOnALostWrench()
    stuck.reset_stop = lambda: type("F", (), {"done": lambda s: True, "result": lambda s: type(
        "R", (), {"success": False, "message": "the F/T stream is still missing"})})()
    with pytest.raises(CellFailure, match="could not be reset before trial 2: the F/T stream is still missing"):
        release_stop(stuck, lambda predicate, seconds: predicate(), 2, timeout_s=0.0)


def test_an_unanswered_start_ends_the_run_as_a_cell_failure_with_the_trials_before_it():
    record = _outcome(True, 10.0, 14.0).record
    client = _SilentSecondStart(record)
    with pytest.raises(CellFailure, match="start_trial did not answer within 10 s") as caught:
        _run_trials(client, 3, lambda predicate, seconds: predicate(), 5.0, None)
    assert caught.value.node == "task_supervisor" and caught.value.trial == 2
    assert [o.record for o in caught.value.outcomes] == [record]
