"""``facet0 cell check``: seeded trials of the plain-Python loop under a named policy, and a per-task results table."""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import statistics
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

from facet0_policy.presets import ResolvedPolicy
from facet0_ros.commands.tooling import (
    ALL_TASKS,
    USER_ERRORS,
    add_policy_arguments,
    format_rate,
    int_in_range,
    policy_from_args,
    policy_line,
    task_selection,
    wilson_interval,
)
from facet0_sim.tasks import TASKS

MAX_TRIALS = 1000
JOB_TRIALS = 4  # trials per worker job: one cell model build serves this many


@dataclass(frozen=True)
class TaskSummary:
    """Per-task figures over its trials (the paper's protocol metrics), and the policy that ran them."""

    task: str
    trials: int
    successes: int
    success_rate: float
    success_ci95: tuple[float, float]  # the 95 % Wilson interval of success_rate
    violation_rate: float
    peak_off_axis_force: float  # N, max over trials
    placement_error_mm: float  # mean over trials that reached insertion
    cycle_time: float  # s, mean over successful trials
    subgoal_success: dict[str, float]  # "index:verb" -> completion rate
    max_switch_jump_mm: float = math.nan  # the largest target step where a new chunk took over, max over trials
    inference_ms_p50: dict[str, float] = field(default_factory=dict)  # slot -> median backend latency, mean of trials
    policy: str = ""  # its label ("learned -> align" for an alias)
    checkpoint: str = ""  # the coarse slot's checkpoint folder ("" for none)
    refinement_checkpoint: str = ""
    privileged: bool = False  # a learned policy on the privileged /sim/expert_view (the state student)
    ft_fault_rate: float = 0.0  # trials ended by a protective stop on a lost F/T wrench
    ended: tuple[str, ...] = ()  # "seed N: reason" of each trial that did not complete
    intervention_rate: float = math.nan  # supervised runs: the share of trials in which the supervisor took over
    recovery_rate: float = math.nan  # supervised runs: the share of detected breaches the policy resolved itself
    detections: int = 0  # supervised runs: breaches detected, over all trials


def add_parser(commands: Any) -> None:
    """Add ``check`` to the ``facet0 cell`` commands."""
    check = commands.add_parser(
        "check", help="run a policy through safety and control on seeded trials",
        description="Run the policy (--policy: coarse slot -> refinement slot) -> safety operator -> 200 Hz "
                    "hybrid controller -> MuJoCo cell loop on seeded randomised trials and print a per-task "
                    "table: success with its 95 % Wilson interval, violation rate, peak off-axis force, "
                    "placement error, cycle time.")
    check.add_argument("--task", type=task_selection, default=("ram",),
                       help=f"one of {', '.join(TASKS.names())} or {ALL_TASKS} (default: ram)")
    check.add_argument("--trials", type=int_in_range("--trials", 1, MAX_TRIALS), default=3,
                       help=f"trials per task, [1, {MAX_TRIALS}] (default: 3)")
    check.add_argument("--seed", type=int_in_range("--seed", 0, 2**31 - 1), default=0,
                       help="seed of the first trial; trial i uses seed + i")
    check.add_argument("--jobs", type=int_in_range("--jobs", 1, 64), default=1,
                       help="worker processes (default: 1)")
    add_policy_arguments(check)
    check.add_argument("--json", action="store_true", help="print one JSON object per task on stdout")
    check.add_argument("--fixture-params", type=Path, default=None, metavar="FILE",
                       help="YAML of fixture overrides, an unseen part (e.g. params/adapt/ram_unseen.yaml): "
                            "cell_sim's fixture_params_file")
    check.add_argument("--trials-json", type=Path, metavar="FILE",
                       help="also write every trial's report (result, sub-goals, jump, latency) to FILE")
    check.set_defaults(func=run_check)


# task, seeds, policy, fixture params file ("": the task's)[, the supervisor's grace window in s (a supervised run)]
Job = tuple[str, tuple[int, ...], ResolvedPolicy, str] | tuple[str, tuple[int, ...], ResolvedPolicy, str, float]


def _run_trials(job: Job) -> list[dict]:
    """Worker: one task's seeds through a fresh loop running the job's policy; plain dicts cross the process
    boundary."""
    from facet0_ros.cell_loop import CellLoop  # noqa: PLC0415 (the loop loads the sim, mujoco: only when a check runs, not for facet0 --help)
    from facet0_ros.config.cell import CellParams  # noqa: PLC0415 (with the loop)

    task, seeds, policy, fixture, *supervised = job
    params = CellParams.load().with_policy(policy)
    if fixture:
        params = dataclasses.replace(params, cell_sim=dataclasses.replace(params.cell_sim, fixture_params_file=fixture))
    supervisor, backends = None, None
    if supervised:
        supervisor, params, backends = _supervised(task, params, policy, supervised[0])
    loop = CellLoop(task, params=params, backends=backends)
    loop.perturbation = supervisor
    try:
        return [_supervised_report(loop, supervisor, seed) if supervisor else _report_dict(loop.run_trial(seed))
                for seed in seeds]
    finally:
        loop.close()


def _supervised(task: str, params: Any, policy: ResolvedPolicy, grace_s: float) -> tuple[Any, Any, Any]:
    """(the supervisor, params, backends) of a supervised run: the shipped envelope with a grace window."""
    from facet0_ros.demos.intervention import InterventionConfig, InterventionSupervisor  # noqa: PLC0415 (the loop)
    from facet0_ros.demos.takeover import switched_params  # noqa: PLC0415 (as above)

    supervisor = InterventionSupervisor(TASKS.get(task), dataclasses.replace(InterventionConfig.load(),
                                                                             grace_s=grace_s))
    return (supervisor, *switched_params(task, params, policy, supervisor))


def _supervised_report(loop: Any, supervisor: Any, seed: int) -> dict:
    """A supervised trial's report with what the supervisor saw: its interventions and every detected breach."""
    report = _report_dict(loop.run_trial(seed))
    supervisor.finish(loop.clock_s)
    return {**report, "supervision": {"interventions": [asdict(m) for m in supervisor.marks],
                                      "detections": [asdict(d) for d in supervisor.detections]}}


def _report_dict(report: Any) -> dict:
    return {"seed": report.seed, "reason": report.record.reason, "result": asdict(report.result),
            "subgoals": [asdict(s) for s in report.subgoals], "wall_time": report.wall_time,
            "max_switch_jump_mm": report.max_switch_jump_mm, "inference_ms_p50": report.inference_ms_p50}


def summarise(task: str, reports: Sequence[dict], policy: ResolvedPolicy | None = None) -> TaskSummary:
    results = [r["result"] for r in reports]
    n = len(results)
    successes = sum(bool(r["success"]) for r in results)
    placement = [r["placement_error_mm"] for r in results if math.isfinite(r["placement_error_mm"])]
    cycles = [r["cycle_time"] for r in results if r["success"]]
    verbs = [s["verb"] for s in reports[0]["subgoals"]]
    subgoal_success = {f"{i}:{v}": sum(r["subgoals"][i]["completed"] for r in reports) / n for i, v in enumerate(verbs)}
    return TaskSummary(
        task=task, trials=n, successes=successes, success_rate=successes / n,
        success_ci95=wilson_interval(successes, n),
        violation_rate=sum(r["violation"] for r in results) / n,
        peak_off_axis_force=max(r["peak_off_axis_force"] for r in results),
        placement_error_mm=sum(placement) / len(placement) if placement else math.nan,
        cycle_time=sum(cycles) / len(cycles) if cycles else math.nan,
        subgoal_success=subgoal_success, max_switch_jump_mm=max(r.get("max_switch_jump_mm", math.nan) for r in reports),
        inference_ms_p50={slot: statistics.fmean(r["inference_ms_p50"][slot] for r in reports)
                          for slot in reports[0].get("inference_ms_p50", {})},
        ft_fault_rate=sum(r.get("reason") == "ft_fault" for r in reports) / n,
        ended=tuple(f"seed {r['seed']}: {r['reason']}" for r in reports if r.get("reason", "complete") != "complete"),
        **_supervision(reports), **(policy.report_fields() if policy else {}))


def _supervision(reports: Sequence[dict]) -> dict[str, float]:
    """The intervention and recovery rates of supervised trials (none for unsupervised ones)."""
    supervised = [r["supervision"] for r in reports if "supervision" in r]
    if not supervised:
        return {}
    detections = [d for s in supervised for d in s["detections"]]
    return {"intervention_rate": sum(bool(s["interventions"]) for s in supervised) / len(supervised),
            "recovery_rate": (sum(d["recovered"] for d in detections) / len(detections)) if detections else math.nan,
            "detections": len(detections)}


def format_table(summaries: Iterable[TaskSummary]) -> str:
    summaries = list(summaries)
    header = (f"{'task':<6} {'trials':>6} {'success [95% CI]':>16} {'violations':>10} {'ft faults':>9} "
              f"{'peak off-axis N':>15} "
              f"{'placement mm':>12} {'cycle s':>8} {'jump mm':>7}  sub-goal completion")
    lines = [header, "-" * len(header)]
    policies = {(s.policy, s.checkpoint, s.refinement_checkpoint) for s in summaries if s.policy}
    lines[:0] = [policy_line(*p) for p in sorted(policies)]
    for s in summaries:
        chain = " ".join(f"{k.split(':')[1]} {v:.0%}" for k, v in s.subgoal_success.items())
        lines.append(f"{s.task:<6} {s.trials:>6} {format_rate(s.successes, s.trials):>16} {s.violation_rate:>10.0%} "
                     f"{s.ft_fault_rate:>9.0%} {s.peak_off_axis_force:>15.1f} {s.placement_error_mm:>12.3f} "
                     f"{s.cycle_time:>8.2f} {s.max_switch_jump_mm:>7.2f}  {chain}")
    for s in summaries:
        if s.ended:
            lines.append(f"{s.task}: not complete: {', '.join(s.ended)}")
    return "\n".join(lines)


def run_check(args: argparse.Namespace) -> int:
    try:  # before any sim is built: an unknown name, a missing checkpoint or backend is one line, exit 2
        policy = policy_from_args(args)
    except USER_ERRORS as error:
        print(f"facet0 cell check: error: {error.args[0] if error.args else error}", file=sys.stderr)
        return 2
    tasks = args.task
    fixture = str(args.fixture_params.resolve()) if args.fixture_params else ""
    if fixture and not args.fixture_params.is_file():
        print(f"facet0 cell check: error: --fixture-params {args.fixture_params}: no such file", file=sys.stderr)
        return 2
    by_task = run_trials(policy, tasks, tuple(range(args.seed, args.seed + args.trials)), args.jobs, fixture)
    summaries = [summarise(task, by_task[task], policy) for task in tasks]
    if args.trials_json:
        args.trials_json.write_text(json.dumps({"policy": policy.report_fields(), "trials": by_task}, indent=1),
                                    encoding="utf-8")
    if args.json:
        for summary in summaries:
            print(json.dumps(asdict(summary)))
    else:
        print(format_table(summaries))
    return 0


def run_trials(policy: ResolvedPolicy, tasks: Sequence[str], seeds: Sequence[int], jobs: int,
               fixture_params: str = "") -> dict[str, list[dict]]:
    """Task -> the reports of its trials (by seed) under ``policy``, in ``jobs`` worker processes, with a progress
    line per finished batch; ``fixture_params`` a YAML of fixture overrides (an unseen part; "" for none)."""
    from facet0_ros.commands.workers import run_jobs  # noqa: PLC0415 (multiprocessing: only when a check runs)

    seeds = tuple(seeds)
    work = [(task, seeds[i:i + JOB_TRIALS], policy, fixture_params) for task in tasks
            for i in range(0, len(seeds), JOB_TRIALS)]
    by_task: dict[str, list[dict]] = {task: [] for task in tasks}
    progress = _Progress(len(tasks) * len(seeds))
    for task, reports in run_jobs(_run_job, work, jobs):
        by_task[task].extend(reports)
        progress.update(task, reports)
    return {task: sorted(reports, key=lambda r: r["seed"]) for task, reports in by_task.items()}


def _run_job(job: Job) -> tuple[str, list[dict]]:
    return job[0], _run_trials(job)


class _Progress:
    """One stderr line per finished batch: trials done of the total, and successes so far per task."""

    def __init__(self, total: int) -> None:
        self.total, self.done, self.successes = total, 0, {}

    def update(self, task: str, reports: list[dict]) -> None:
        self.done += len(reports)
        self.successes[task] = self.successes.get(task, 0) + sum(r["result"]["success"] for r in reports)
        bar = "#" * round(30 * self.done / self.total)
        tally = " ".join(f"{t} {n}" for t, n in self.successes.items())
        print(f"[cell check] [{bar:<30}] {self.done}/{self.total} trials  successes: {tally}",
              file=sys.stderr, flush=True)
