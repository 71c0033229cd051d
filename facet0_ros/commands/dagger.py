"""``facet0 dagger``: rounds of DAgger for a learned policy's coarse slot, the scripted expert labelling every state.

Each round: episodes in the plain loop where the expert's plan is executed in a share beta of the coarse
decisions and the student's chunk in the others (``DecisionMix`` on the takeover machinery of
``facet0 demos record --takeover``; beta halves every round), every tick of them then labelled with the
expert's plan for that tick's state (``dataset build --labels plan``: a student's executed rows are never
labels); the demonstrations and every round's episodes so far built into one dataset; the student fine-tuned
on it from the last round's weights; an evaluation on held-out seeds. Round 0's evaluation is the plain
behaviour-cloning row of the table. Everything is kept per round and resumes::

    OUT/bc/evaluation.json        the starting checkpoint's held-out trials (plain BC)
    OUT/round_R/episodes/         that round's episode bags
    OUT/round_R/dataset/          the demonstrations and rounds 0..R, plan-labelled (started from a hard-linked
                                  copy of round R-1's, or of --dataset: only the new bags are built)
    OUT/round_R/train/checkpoint  the fine-tuned student (kept)
    OUT/round_R/evaluation.json   its held-out trials
    OUT/table.md                  one row per stage: success per task, mean, violations (Wilson 95 % intervals)
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
from pathlib import Path
from typing import Any

from facet0_ros.commands.tooling import format_rate, int_in_range, task_selection, wilson_interval
from facet0_ros.demos.cli import EVALUATION_SEEDS_FROM, add_recording_arguments, learned_policy_problem, record_plans
from facet0_ros.demos.record import PLAIN, EpisodePlan
from facet0_sim.tasks import TASKS

DEFAULT_SEED = 70_000  # DAgger episode seeds: above refine's (60000), below evaluation's
BETA_DECAY = 0.5  # beta of round R: BETA * BETA_DECAY ** R
EPILOG = """example:
  facet0 dagger --policy state --task all --rounds 3 --episodes 20 --beta 0.5 --demos data/demos --jobs 2 \\
      -o runs/dagger/state
"""


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("dagger", help="rounds of DAgger: the student drives, the expert labels",
                                   description=__doc__, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", required=True, help="the learned policy the rounds start from (its coarse "
                                                        "checkpoint is fine-tuned; e.g. state)")
    parser.add_argument("--checkpoint", type=Path, default=None, metavar="DIR",
                        help="start from this coarse checkpoint instead of the policy's")
    parser.add_argument("--task", type=task_selection, required=True, help=f"one of {', '.join(TASKS.names())} or all")
    parser.add_argument("--rounds", type=int_in_range("--rounds", 1, 100), default=1, help="rounds (default: 1)")
    parser.add_argument("--episodes", type=int_in_range("--episodes", 1, 10_000), required=True,
                        help="episodes per task and round")
    parser.add_argument("--beta", type=float, default=0.5,
                        help=f"the expert's share of round 0's decisions, [0, 1]; x {BETA_DECAY} each round "
                             "(default 0.5)")
    parser.add_argument("--seed", type=int_in_range("--seed", 0, EVALUATION_SEEDS_FROM - 1), default=DEFAULT_SEED,
                        help=f"seed of each task's first episode in round 0; round R starts at SEED + R * EPISODES "
                             f"(default {DEFAULT_SEED})")
    parser.add_argument("--demos", type=Path, action="append", default=[], metavar="DIR",
                        help="demonstration bags every round's dataset includes (repeatable; default: none)")
    parser.add_argument("--dataset", type=Path, default=None, metavar="DIR",
                        help="a dataset already built from the --demos bags with --labels plan: round 0's starts "
                             "from a copy of it (hard links) and builds only the bags it lacks (default: none)")
    parser.add_argument("--train-config", type=Path, default=None, metavar="YAML",
                        help="TrainConfig fields the fine-tune replaces in the student's own training config (its "
                             "checkpoint's; default: params/train/dagger.yaml)")
    parser.add_argument("--steps", type=int_in_range("--steps", 1, 10**7), default=1500,
                        help="fine-tuning updates per round (default 1500)")
    parser.add_argument("--eval-trials", type=int_in_range("--eval-trials", 0, 1000), default=20,
                        help="held-out trials per task after each round, seeds from 100000 (default 20; 0: none)")
    add_recording_arguments(parser)
    parser.set_defaults(func=run, mode=PLAIN)


def round_beta(beta: float, index: int) -> float:
    """The expert's share of round ``index``'s decisions."""
    return beta * BETA_DECAY ** index


def _problem(args: argparse.Namespace) -> str | None:
    problem = learned_policy_problem("--policy", args.policy) if args.checkpoint is None else None
    if not 0.0 <= args.beta <= 1.0:
        return f"--beta = {args.beta}, allowed [0, 1]"
    if args.seed + args.rounds * args.episodes > EVALUATION_SEEDS_FROM:
        return f"--seed {args.seed} + --rounds x --episodes reaches the evaluation seeds ({EVALUATION_SEEDS_FROM})"
    if args.dataset is not None and not (args.dataset / "dataset.json").is_file():
        return f"--dataset: {args.dataset} is not a built dataset (no dataset.json)"
    missing = [str(d) for d in args.demos if not d.is_dir()]
    return problem or (f"--demos: no such folder {', '.join(missing)}" if missing else None)


def run(args: argparse.Namespace) -> int:
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (the presets: only when running)

    problem = _problem(args)
    if problem:
        print(f"facet0 dagger: error: {problem}", file=sys.stderr)
        return 2
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    policy = resolve_policy(args.policy, checkpoint=str(args.checkpoint) if args.checkpoint else None)
    config = args.train_config or _train_config()
    rows = [("plain BC", _evaluate(policy, args, out / "bc" / "evaluation.json"))]
    checkpoint = Path(policy.coarse_checkpoint)
    for index in range(args.rounds):
        round_dir = out / f"round_{index}"
        code = _collect(args, index, round_dir / "episodes", policy.name, checkpoint)
        if code:
            return code
        start = args.dataset if index == 0 else out / f"round_{index - 1}" / "dataset"
        dataset = _dataset(args.demos + [out / f"round_{k}" / "episodes" for k in range(index + 1)],
                           round_dir / "dataset", start, args.jobs)
        checkpoint = _fine_tune(config, dataset, round_dir / "train", checkpoint, args.steps)
        print(f"round {index}: fine-tuned coarse checkpoint {checkpoint}", file=sys.stderr)
        evaluation = _evaluate(dataclasses.replace(policy, coarse_checkpoint=str(checkpoint)), args,
                               round_dir / "evaluation.json")
        rows.append((f"DAgger round {index} (beta {round_beta(args.beta, index):g})", evaluation))
        _write_table(out / "table.md", rows, policy.label)
    _write_table(out / "table.md", rows, policy.label)
    print((out / "table.md").read_text(encoding="utf-8"))
    return 0


def _train_config() -> Path:
    from msg_schemas.share import params_dir  # noqa: PLC0415

    return params_dir() / "train" / "dagger.yaml"


def _collect(args: argparse.Namespace, index: int, folder: Path, policy: str, checkpoint: Path) -> int:
    first = args.seed + index * args.episodes
    beta = round_beta(args.beta, index)
    plans = [EpisodePlan(task, first + i, False, takeover=policy, checkpoint=str(checkpoint), dagger_beta=beta)
             for task in args.task for i in range(args.episodes)]
    return record_plans(plans, argparse.Namespace(**{**vars(args), "output": folder}), unit=f"round {index}")


def _dataset(bags: list[Path], root: Path, start: Path | None = None, jobs: int = 1) -> Path:
    """Every tick of ``bags`` labelled with the expert's plan for its state, in ``jobs`` worker processes; failed
    trials kept (their labels are the expert's all the same). A new ``root`` starts as a copy of the dataset
    ``start`` (None: empty)."""
    from tqdm import tqdm  # noqa: PLC0415

    from facet0_policy.data.build import BuildOptions, build_dataset  # noqa: PLC0415
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415
    from facet0_ros.commands.workers import run_jobs  # noqa: PLC0415 (multiprocessing: only when building)

    options = BuildOptions(SampleConfig.from_params(labels="plan"), include_failed=True)
    if start is not None and not (root / "dataset.json").exists():
        copy_dataset(start, root)
    report = build_dataset(bags, root, options, progress=lambda items: tqdm(items, desc="dataset", unit="bag",
                                                                            file=sys.stderr),
                           map_jobs=lambda function, items: run_jobs(function, items, jobs))
    print(report.summary(), file=sys.stderr)
    return root


def copy_dataset(source: Path, target: Path) -> None:
    """``source``'s dataset at ``target``: its episode files hard-linked (a build replaces an episode's folder, never
    writes into its files), its manifest copied (rewritten in place by each build)."""
    partial = target.with_name(target.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    shutil.copytree(source, partial, copy_function=os.link, ignore=shutil.ignore_patterns("dataset.json"))
    shutil.copy2(source / "dataset.json", partial / "dataset.json")
    partial.rename(target)


def _fine_tune(overrides: Path, dataset: Path, run_dir: Path, init: Path, steps: int) -> Path:
    """The student fine-tuned ``steps`` updates on ``dataset`` from ``init``, under ``init``'s own training config
    with the fields of the YAML ``overrides`` (a rerun resumes the run folder). Its own config: a checkpoint trained
    with relative rotations or per-verb statistics is fine-tuned with them."""
    import yaml  # noqa: PLC0415

    from facet0_policy.refine.round import update_train_config  # noqa: PLC0415 (torch: only when training)
    from facet0_policy.train.trainer import Trainer  # noqa: PLC0415

    fields = yaml.safe_load(overrides.read_text(encoding="utf-8")) or {}
    if not isinstance(fields, dict):
        raise ValueError(f"{overrides}: expected a mapping of TrainConfig fields")
    config = update_train_config(init, {**fields, "steps": steps}, str(overrides))
    return Trainer(config, dataset, run_dir, init=init).run()


def _evaluate(policy: Any, args: argparse.Namespace, path: Path) -> dict[str, Any] | None:
    """The policy's held-out trials, kept in ``path`` (a rerun does not evaluate again); None with --eval-trials 0."""
    from facet0_ros.commands.cell_check import format_table, run_trials, summarise  # noqa: PLC0415 (the cell)

    if not args.eval_trials:
        return None
    if path.is_file():
        return json.loads(path.read_text(encoding="utf-8"))
    seeds = range(EVALUATION_SEEDS_FROM, EVALUATION_SEEDS_FROM + args.eval_trials)
    by_task = run_trials(policy, args.task, seeds, args.jobs)
    summaries = [summarise(task, reports, policy) for task, reports in by_task.items()]
    print(format_table(summaries), file=sys.stderr)
    record = {"policy": policy.report_fields(), "trials": by_task,
              "tasks": {s.task: {"successes": s.successes, "trials": s.trials, "violation_rate": s.violation_rate,
                                 "subgoal_success": s.subgoal_success} for s in summaries}}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(record, indent=1, default=float), encoding="utf-8")
    return record


def _write_table(path: Path, rows: list[tuple[str, dict[str, Any] | None]], label: str) -> None:
    """One row per stage: success per task (Wilson 95 %), the mean, violations."""
    evaluated = [(name, record) for name, record in rows if record is not None]
    tasks = list(evaluated[0][1]["tasks"]) if evaluated else []
    lines = [f"# DAgger of {label}", "", "| stage | " + " | ".join(tasks) + " | mean | violations |",
             "|---|" + "---|" * (len(tasks) + 2)]
    for name, record in evaluated:
        figures = record["tasks"]
        cells = [format_rate(figures[t]["successes"], figures[t]["trials"]) for t in tasks]
        successes, trials = (sum(figures[t][k] for t in tasks) for k in ("successes", "trials"))
        low, high = wilson_interval(successes, trials)
        violations = sum(figures[t]["violation_rate"] * figures[t]["trials"] for t in tasks) / max(trials, 1)
        lines.append(f"| {name} | " + " | ".join(cells) +
                     f" | {successes / max(trials, 1):.0%} [{low:.0%}-{high:.0%}] | {violations:.1%} |")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
