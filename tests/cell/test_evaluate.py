"""``facet0 cell evaluate``: batches written as they finish, a rerun resumes, the table per policy and task."""
from __future__ import annotations

import json
import math

import pytest

from facet0_ros.commands import cli, evaluate


def _fake_job(calls: list):
    def run_job(job):
        task, seeds, policy, fixture, *supervised = job
        assert fixture == ""  # no unseen part: the task's own fixture
        calls.append((policy.name, task, seeds, *supervised))
        reports = [{"seed": s, "result": {"success": s % 2 == 0, "violation": False, "peak_off_axis_force": 1.0,
                                           "placement_error_mm": 0.02, "cycle_time": 12.0 if s % 2 == 0 else math.nan},
                    "subgoals": [{"verb": "push", "completed": True}, {"verb": "press", "completed": s % 2 == 0}],
                    "max_switch_jump_mm": 0.5,
                    "inference_ms_p50": {"coarse_policy": 1.0}} for s in seeds]
        for report in reports if supervised else ():  # every third trial taken over; two breaches, one recovered
            took_over = report["seed"] % 3 == 0
            report["supervision"] = {"interventions": [{"reason": "stalled"}] if took_over else [],
                                     "detections": [{"recovered": True}, {"recovered": False}]}
        return task, reports
    return run_job


def test_evaluate_writes_batches_resumes_and_tabulates(tmp_path, monkeypatch, capsys) -> None:
    calls: list = []
    monkeypatch.setattr(evaluate, "_run_job", _fake_job(calls))
    argv = ["cell", "evaluate", "--policies", "scripted,no-such-policy", "--trials", "6", "--task", "lever",
            "--jobs", "1", "-o", str(tmp_path)]
    assert cli.main(argv) == 0
    assert [c[2] for c in calls] == [(100000, 100001, 100002, 100003), (100004, 100005)]  # batches of 4
    assert sorted(p.name for p in (tmp_path / "scripted" / "lever").iterdir()) == ["100000.json", "100004.json"]
    out, err = capsys.readouterr()
    assert "no-such-policy: skipped" in err
    table = (tmp_path / "table.md").read_text()
    assert table.strip() == out.strip()
    row = next(line for line in table.splitlines() if line.startswith("| scripted"))
    assert "50% [19-81]" in row and "| 6 |" in row  # 3 of 6, its Wilson interval, trials per task
    assert next(line for line in table.splitlines() if line.startswith("| no-such-policy")).count("n/a") >= 3
    assert "| scripted | lever | push 100%, press 50% |" in table.splitlines()  # where the failed trials stopped

    (tmp_path / "scripted" / "lever" / "100004.json").unlink()  # as if interrupted before the last batch
    assert cli.main(argv) == 0
    assert [c[2] for c in calls[2:]] == [(100004, 100005)]  # only the missing batch runs again
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["scripted"][0]["trials"] == 6 and results["scripted"][0]["successes"] == 3


def test_a_supervised_evaluation_adds_rows_with_the_intervention_and_recovery_rates(tmp_path, monkeypatch) -> None:
    calls: list = []
    monkeypatch.setattr(evaluate, "_run_job", _fake_job(calls))
    argv = ["cell", "evaluate", "--policies", "scripted", "--trials", "6", "--task", "lever", "--jobs", "1",
            "--supervised", "--grace", "0.5", "-o", str(tmp_path)]
    assert cli.main(argv) == 0
    assert sorted(c[3:] for c in calls) == [(), (), (0.5,), (0.5,)]  # each batch once plain, once supervised
    lines = (tmp_path / "table.md").read_text().splitlines()
    assert "| interventions | recovery |" in lines[0]
    row = next(line for line in lines if line.startswith("| scripted@supervised"))
    assert "| 33% | 50% of 12 |" in row  # seeds 100000 and 100003 of six taken over; 6 of 12 breaches recovered
    assert "| - | - |" in next(line for line in lines if line.startswith("| scripted |"))
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["scripted@supervised"][0]["detections"] == 12 and math.isnan(results["scripted"][0]["recovery_rate"])
    with pytest.raises(SystemExit) as refused:  # argparse names the option and its range
        cli.main(argv[:-4] + ["--grace", "-1", "--supervised", "-o", str(tmp_path)])
    assert refused.value.code == 2
