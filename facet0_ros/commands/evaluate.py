"""``facet0 cell evaluate``: the evaluation protocol of docs/policy.md, resumable, ending in one markdown table.

Each policy runs on held-out seeds (from 100000: the demonstrations use seeds from 0) on every task,
the main policies on ``--trials`` seeds per task, the ablations on the first ``--ablation-trials``
of the same seeds. Every batch of trials is written to ``OUT/<policy>/<task>/<first seed>.json`` as
it finishes, so an interrupted evaluation resumes where it stopped; ``OUT/table.md`` and
``OUT/results.json`` are rewritten at the end from everything in ``OUT``.

``--supervised`` runs every policy under the intervention supervisor as well (``facet0_ros.demos.intervention``:
the scripted expert takes over where a trial leaves its sub-goal's envelope, ``--grace`` seconds after it first
sees the breach), as ``<policy>@supervised`` rows with the paper's intervention rate (the share of trials in which
it took over) and recovery rate (the share of detected breaches the policy resolved itself within the grace
window). A supervised trial's success counts the supervisor's help: read it beside the unsupervised row.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from dataclasses import asdict
from pathlib import Path
from typing import Any, Sequence

from facet0_ros.commands.cell_check import JOB_TRIALS, TaskSummary, _run_job, summarise
from facet0_ros.commands.tooling import ALL_TASKS, float_in_range, format_rate, int_in_range, task_selection

MAIN_POLICIES = ("scripted", "align")
ABLATIONS = ("align-coarse-only", "align-wrench-input", "align-action-only")
EVALUATION_SEED = 100000
SUPERVISED = "@supervised"  # the suffix of a policy's supervised rows and folder


def add_parser(commands: Any) -> None:
    """Add ``evaluate`` to the ``facet0 cell`` commands."""
    evaluate = commands.add_parser("evaluate", help="the evaluation table: policies x tasks on held-out seeds",
                                   description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    evaluate.add_argument("--policies", default=",".join(MAIN_POLICIES + ABLATIONS),
                          help="comma-separated policy names, in table order (default: %(default)s)")
    evaluate.add_argument("--trials", type=int_in_range("--trials", 1, 1000), default=50,
                          help="trials per task of the main policies (%s; default 50)" % ", ".join(MAIN_POLICIES))
    evaluate.add_argument("--ablation-trials", type=int_in_range("--ablation-trials", 1, 1000), default=20,
                          help="trials per task of every other policy: the first of the same seeds (default 20)")
    evaluate.add_argument("--seed", type=int_in_range("--seed", 0, 2**31 - 1), default=EVALUATION_SEED,
                          help=f"the first seed (default {EVALUATION_SEED}: disjoint from the demonstrations)")
    evaluate.add_argument("--task", type=task_selection, default=task_selection(ALL_TASKS),
                          help=f"tasks, or {ALL_TASKS} (default)")
    evaluate.add_argument("--jobs", type=int_in_range("--jobs", 1, 64), default=2, help="worker processes")
    evaluate.add_argument("--supervised", action="store_true",
                          help="also run every policy under the intervention supervisor (<policy>@supervised rows "
                               "with intervention and recovery rates)")
    evaluate.add_argument("--grace", type=float_in_range("--grace", 0.0, 30.0), default=1.0, metavar="S",
                          help="with --supervised: s between the supervisor seeing a breach and taking over, "
                               "[0, 30] (default 1.0)")
    evaluate.add_argument("-o", "--output", type=Path, default=Path("runs/eval"), metavar="DIR",
                          help="where the trials and the table go (default: %(default)s); rerun to resume")
    evaluate.set_defaults(func=run_evaluate)


def _batch_file(output: Path, policy: str, task: str, first_seed: int) -> Path:
    return output / policy / task / f"{first_seed}.json"


def _evaluate_job(item: tuple[str, Any]) -> tuple[str, str, list[dict]]:
    """Worker: one batch of a policy's trials on one task."""
    name, job = item
    task, reports = _run_job(job)
    return name, task, reports


def run_evaluate(args: argparse.Namespace) -> int:
    from facet0_ros.commands.tooling import USER_ERRORS, policy_from_args  # noqa: PLC0415 (resolving loads the presets)
    from facet0_ros.commands.workers import run_jobs  # noqa: PLC0415 (multiprocessing: only when trials run)

    names = [n.strip() for n in args.policies.split(",") if n.strip()]
    resolved, unavailable = {}, {}
    for name in names:
        try:
            resolved[name] = policy_from_args(argparse.Namespace(policy=name, checkpoint=None,
                                                                 refinement_checkpoint=None))
        except USER_ERRORS as error:
            unavailable[name] = str(error.args[0] if error.args else error)
            print(f"[cell evaluate] {name}: skipped: {unavailable[name]}", file=sys.stderr)
    jobs = []
    runs = [(name, policy, ()) for name, policy in resolved.items()]
    if args.supervised:
        runs += [(name + SUPERVISED, policy, (args.grace,)) for name, policy in resolved.items()]
        names += [name + SUPERVISED for name in names]
    for name, policy, supervision in runs:
        trials = args.trials if name.removesuffix(SUPERVISED) in MAIN_POLICIES else args.ablation_trials
        seeds = list(range(args.seed, args.seed + trials))
        for task in args.task:
            for i in range(0, len(seeds), JOB_TRIALS):
                batch = tuple(seeds[i:i + JOB_TRIALS])
                if not _batch_file(args.output, name, task, batch[0]).exists():
                    jobs.append((name, (task, batch, policy, "", *supervision)))
    print(f"[cell evaluate] {len(jobs)} batch(es) of up to {JOB_TRIALS} trials to run", file=sys.stderr)
    for done, (name, task, reports) in enumerate(run_jobs(_evaluate_job, jobs, args.jobs), 1):
        first = min(r["seed"] for r in reports)
        path = _batch_file(args.output, name, task, first)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(reports), encoding="utf-8")
        wins = sum(r["result"]["success"] for r in reports)
        print(f"[cell evaluate] {done}/{len(jobs)} {name} {task} seeds {first}..{first + len(reports) - 1}: "
              f"{wins}/{len(reports)} succeeded", file=sys.stderr, flush=True)
    table = collect(args.output, names, args.task, resolved, unavailable)
    print(table)
    return 0


def collect(output: Path, names: Sequence[str], tasks: Sequence[str], resolved: dict, unavailable: dict) -> str:
    """Summaries of every trial under ``output``: ``table.md`` and ``results.json`` written, the table returned."""
    summaries: dict[str, list[TaskSummary]] = {}
    for name in names:
        rows = []
        for task in tasks:
            reports = sorted((r for f in sorted((output / name / task).glob("*.json"))
                              for r in json.loads(f.read_text(encoding="utf-8"))), key=lambda r: r["seed"])
            if reports:
                rows.append(summarise(task, reports, resolved.get(name.removesuffix(SUPERVISED))))
        summaries[name] = rows
    (output / "results.json").write_text(json.dumps(
        {name: [asdict(s) for s in rows] for name, rows in summaries.items()}, indent=1), encoding="utf-8")
    table = format_markdown(summaries, tasks, unavailable) + "\n\n" + format_subgoals(summaries)
    (output / "table.md").write_text(table + "\n", encoding="utf-8")
    return table


def format_markdown(summaries: dict[str, list[TaskSummary]], tasks: Sequence[str], unavailable: dict) -> str:
    """The issue's table: success [95 % Wilson] per task, the mean over tasks, violations, placement error."""
    supervised = any(math.isfinite(s.intervention_rate) for rows in summaries.values() for s in rows)
    header = ["policy", *(t.upper() if t != "disk" else "Disk" for t in tasks), "mean", "violations", "placement mm",
              *(("interventions", "recovery") if supervised else ()), "trials/task"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, rows in summaries.items():
        if name in unavailable:
            lines.append(f"| {name} | " + " | ".join(["n/a"] * (len(header) - 2)) + f" | {unavailable[name]} |")
            continue
        by_task = {s.task: s for s in rows}
        cells = [format_rate(by_task[t].successes, by_task[t].trials) if t in by_task else "-" for t in tasks]
        trials = sum(s.trials for s in rows)
        mean = statistics.fmean(s.success_rate for s in rows) if rows else math.nan
        violations = sum(s.violation_rate * s.trials for s in rows) / trials if trials else math.nan
        placements = [s.placement_error_mm for s in rows if math.isfinite(s.placement_error_mm)]
        placement = statistics.fmean(placements) if placements else math.nan
        per_task = sorted({s.trials for s in rows})
        rates = f" {_supervision_cells(rows)} |" if supervised else ""
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {mean:.0%} | {violations:.1%} | {placement:.3f} |"
                     f"{rates} {'/'.join(map(str, per_task))} |")
    return "\n".join(lines)


def _supervision_cells(rows: Sequence[TaskSummary]) -> str:
    """The intervention rate over a supervised policy's trials and the recovery rate over its detections
    ("-" for an unsupervised row or no detection)."""
    supervised = [s for s in rows if math.isfinite(s.intervention_rate)]
    if not supervised:
        return "- | -"
    trials = sum(s.trials for s in supervised)
    interventions = sum(s.intervention_rate * s.trials for s in supervised) / trials
    detections = sum(s.detections for s in supervised)
    recovered = sum(s.recovery_rate * s.detections for s in supervised if s.detections)
    return f"{interventions:.0%} | " + (f"{recovered / detections:.0%} of {detections}" if detections else "-")


def format_subgoals(summaries: dict[str, list[TaskSummary]]) -> str:
    """Where the trials stop: per policy and task, the share of trials that completed each sub-goal of the chain."""
    lines = ["| policy | task | sub-goals completed (share of trials, in chain order) |", "|---|---|---|"]
    for name, rows in summaries.items():
        for s in rows:
            chain = ", ".join(f"{k.split(':', 1)[1]} {v:.0%}" for k, v in s.subgoal_success.items())
            lines.append(f"| {name} | {s.task} | {chain} |")
    return "\n".join(lines)
