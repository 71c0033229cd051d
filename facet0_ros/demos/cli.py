"""``facet0 demos record``: expert demonstrations, one bag per episode, in parallel, resumable."""
from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

from facet0_ros.commands.tooling import ALL_TASKS, int_in_range, task_selection
from facet0_ros.demos.record import (
    DEMO_TOPICS,
    LOCKSTEP,
    MODES,
    PLAIN,
    EpisodeOutcome,
    EpisodePlan,
    batches,
    pending,
    plan_episodes,
    record_batch,
    remove_partial,
)
from facet0_sim.tasks import TASKS

EVALUATION_SEEDS_FROM = 100_000  # held-out evaluation seeds start here (docs/data.md)
MAX_EPISODES = 100_000


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--perturb must be a number, got {text!r}") from None
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"--perturb = {value} out of range [0, 1]")
    return value


def add_parser(subparsers: Any) -> None:
    demos = subparsers.add_parser("demos", help="record expert demonstrations as bags",
                                  description="Expert demonstrations (the scripted expert stands in for "
                                              "teleoperation): one bag per episode.")
    commands = demos.add_subparsers(dest="demos_command", metavar="COMMAND", required=True)
    record = commands.add_parser(
        "record", help="record episodes of the scripted expert, one bag each",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Record episodes of the scripted expert through the cell's own cores, one bag per episode "
                    "(<task>_<seed>/, the layout `facet0 bag record` writes) with the topics a policy and a "
                    "critic are trained from. Rerunning the same command resumes: recorded episodes are "
                    "skipped, unfinished ones (Ctrl-C, a crash) are removed and recorded again.",
        epilog=f"topics recorded: {' '.join(DEMO_TOPICS)}\n\n"
               "example: facet0 demos record --task all --episodes 240 --seed 0 --perturb 0.2 --jobs 2 -o data/demos")
    record.add_argument("--task", type=task_selection, required=True,
                        help=f"one of {', '.join(TASKS.names())} or {ALL_TASKS}")
    record.add_argument("--episodes", type=int_in_range("--episodes", 1, MAX_EPISODES), required=True,
                        help="episodes per task; episode i has seed SEED + i")
    record.add_argument("--seed", type=int_in_range("--seed", 0, EVALUATION_SEEDS_FROM - 1), default=0,
                        help=f"seed of each task's first episode, [0, {EVALUATION_SEEDS_FROM - 1}] (evaluation "
                             f"seeds start at {EVALUATION_SEEDS_FROM})")
    record.add_argument("--perturb", type=_fraction, default=0.0,
                        help="fraction of recovery episodes, [0, 1]: bounded perturbations of the executed target "
                             "in free-space, align and insert phases, marked on /demo/perturbation (plain mode)")
    record.add_argument("--takeover", metavar="POLICY", default="",
                        help="a learned policy (e.g. align) that drives the arm in windows of every episode, the "
                             "expert taking over after each: DAgger-style data from the states the policy visits; "
                             "its targets are masked like a perturbation's (plain mode; not with --perturb)")
    record.add_argument("--mode", choices=MODES, default=PLAIN,
                        help="plain: the plain-Python loop of the nodes' cores, no DDS (fast); lockstep: the ROS "
                             "graph in one process, recorded by the recorder node (default: plain)")
    add_recording_arguments(record)
    record.set_defaults(func=run_record)


def add_recording_arguments(parser: argparse.ArgumentParser) -> None:
    """The options every episode recording shares (``demos record``, ``rollouts collect``): where and how many
    at once."""
    parser.add_argument("--jobs", type=int_in_range("--jobs", 1, 256), default=1, help="worker processes (default: 1)")
    parser.add_argument("--ray", metavar="ADDRESS", default=None,
                        help="run the episodes as tasks on a Ray cluster at ADDRESS ('local': a local instance); "
                             "needs the ray extra; the output folder must be shared by the cluster's machines")
    parser.add_argument("--batch", type=int_in_range("--batch", 1, 1000), default=4,
                        help="episodes per worker job (one cell is built per job; default: 4)")
    parser.add_argument("--timeout", type=float, default=40.0, help="s of sim time before a trial fails (default 40)")
    parser.add_argument("--params-dir", default="", help="folder of params files (default: the shipped params/)")
    parser.add_argument("-o", "--output", required=True, type=Path, help="folder the episode bags go in")


def _check(args: argparse.Namespace) -> str | None:
    if args.seed + args.episodes > EVALUATION_SEEDS_FROM:
        return (f"--seed {args.seed} + --episodes {args.episodes} reaches the evaluation seeds (from "
                f"{EVALUATION_SEEDS_FROM}); demonstration seeds must stay below them")
    if args.mode == LOCKSTEP and (args.perturb > 0.0 or args.takeover):
        return ("--perturb and --takeover run in --mode plain only (they sit in the plain loop's safety input and "
                "policy slots)")
    if args.takeover and args.perturb > 0.0:
        return "--takeover and --perturb exclude each other: an episode is one or the other"
    if args.takeover and (problem := learned_policy_problem("--takeover", args.takeover)):
        return problem
    if not 1.0 <= args.timeout <= 600.0:
        return f"--timeout = {args.timeout} s out of range [1, 600]"
    return None


def learned_policy_problem(option: str, name: str) -> str | None:
    """Why the policy ``name`` given as ``option`` cannot drive a recording (unknown, no weights, not learned)."""
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (the presets: only for a learned policy)

    try:
        policy = resolve_policy(name)
    except (KeyError, FileNotFoundError, ValueError) as error:
        return f"{option} {name!r}: {error.args[0] if error.args else error}"
    if not policy.coarse_checkpoint:
        return f"{option} {name!r}: not a learned policy (its coarse slot has no checkpoint)"
    return None


def record_job(job: tuple[tuple[EpisodePlan, ...], str, str, str, float]) -> list[EpisodeOutcome]:
    """Worker: one batch of one task's episodes."""
    plans, out_dir, mode, params_dir, timeout = job
    return list(record_batch(plans, out_dir, mode, params_dir, timeout))


def run_record(args: argparse.Namespace) -> int:
    problem = _check(args)
    if problem:
        print(f"facet0 demos record: error: {problem}", file=sys.stderr)
        return 2
    return record_plans(plan_episodes(args.task, args.episodes, args.seed, args.perturb, args.takeover), args)


def record_plans(plans: Sequence[EpisodePlan], args: argparse.Namespace, unit: str = "demos") -> int:
    """Record the episodes of ``plans`` not in ``args.output`` yet (its mode, jobs, Ray, batch, params, timeout);
    a summary table at the end; 130 on Ctrl-C, the unfinished bags removed."""
    from facet0_ros.commands.workers import run_jobs  # noqa: PLC0415 (multiprocessing and Ray: only when recording)

    out_dir = args.output
    out_dir.mkdir(parents=True, exist_ok=True)
    removed = remove_partial(out_dir)
    if removed:
        print(f"removed {len(removed)} unfinished bag(s) of an interrupted recording: {', '.join(removed)}",
              file=sys.stderr)
    todo, done = pending(plans, out_dir)
    print(f"{len(done)} of {len(todo) + len(done)} episodes already recorded in {out_dir}; recording {len(todo)} "
          f"({args.mode}, {'Ray ' + args.ray if args.ray else f'{args.jobs} job(s)'})", file=sys.stderr)
    jobs = [(batch, str(out_dir), args.mode, args.params_dir, args.timeout) for batch in batches(todo, args.batch)]
    progress = _Progress(len(todo), unit)
    recorded: list[EpisodeOutcome] = []
    try:
        for outcomes in run_jobs(record_job, jobs, args.jobs, args.ray):
            recorded.extend(outcomes)
            progress.update(outcomes)
    except KeyboardInterrupt:
        progress.close()
        removed = remove_partial(out_dir)
        print(f"interrupted: {len(recorded)} episode(s) recorded this run, {len(removed)} unfinished bag(s) removed; "
              "rerun the same command to resume", file=sys.stderr)
        return 130
    progress.close()
    remove_partial(out_dir)  # the (empty) staging folder
    print(summary_table(done + recorded, progress.elapsed_s, recorded))
    return 0


class _Progress:
    """A progress bar of episodes with the successes and the rate in episodes per wall minute."""

    def __init__(self, total: int, unit: str = "demos") -> None:
        from tqdm import tqdm  # noqa: PLC0415 (only while recording)

        self._bar = tqdm(total=total, unit="ep", desc=unit, file=sys.stderr, dynamic_ncols=True)
        self._start = time.monotonic()
        self.successes = 0

    @property
    def elapsed_s(self) -> float:
        return time.monotonic() - self._start

    def update(self, outcomes: Sequence[EpisodeOutcome]) -> None:
        self.successes += sum(o.success for o in outcomes)
        self._bar.update(len(outcomes))
        rate = self._bar.n / max(self.elapsed_s, 1e-9) * 60.0
        self._bar.set_postfix_str(f"{self.successes} ok, {rate:.1f} ep/min")

    def close(self) -> None:
        self._bar.close()


def summary_table(outcomes: Sequence[EpisodeOutcome], elapsed_s: float, recorded: Sequence[EpisodeOutcome]) -> str:
    """Per task: episodes, successes, recovery episodes (and their successes), sim time and size; for rollouts
    also the episodes with an intervention, and the interventions and those whose sub-goal was completed."""
    rollouts = any(o.rollout for o in outcomes)
    header = (f"{'task':<6} {'episodes':>8} {'success':>8} {'recovery':>8} {'recov ok':>8} {'sim s':>7} "
              f"{'MB/ep':>6} {'GB':>6}" + (f" {'interv ep':>9} {'interv':>6} {'sub-goal ok':>11}" if rollouts else ""))
    lines = [header, "-" * len(header)]
    tasks = Counter(o.task for o in outcomes)
    for task in tasks:
        mine = [o for o in outcomes if o.task == task]
        recovery = [o for o in mine if o.perturbed]
        size = sum(o.bag_bytes for o in mine)
        marks = [m for o in mine for m in o.interventions]
        extra = (f" {sum(bool(o.interventions) for o in mine):>9} {len(marks):>6} "
                 f"{sum(m['completed'] for m in marks):>11}") if rollouts else ""
        lines.append(f"{task:<6} {len(mine):>8} {sum(o.success for o in mine):>8} {len(recovery):>8} "
                     f"{sum(o.success for o in recovery):>8} {sum(o.sim_time_s for o in mine) / len(mine):>7.1f} "
                     f"{size / len(mine) / 1e6:>6.2f} {size / 1e9:>6.2f}{extra}")
    if recorded:
        lines.append(f"recorded {len(recorded)} episode(s) this run in {elapsed_s / 60.0:.1f} min: "
                     f"{len(recorded) / max(elapsed_s, 1e-9) * 60.0:.2f} episodes per wall minute")
    return "\n".join(lines)
