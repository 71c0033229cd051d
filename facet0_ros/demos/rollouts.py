"""``facet0 rollouts collect``: a learned policy's rollouts, one bag per episode, optionally with interventions.

The bags have the layout of the demonstrations (``facet0 demos record``: ``<task>_<seed>/`` with its
``episode.json``), through the same plain-Python loop of the nodes' cores, in parallel and resumable. With
``--intervene`` the scripted expert supervises: it takes over where the rollout leaves a sub-goal's envelope
and hands back after recovering (``facet0_ros.demos.intervention``, ``params/rollouts/intervention.yaml``);
each intervention is marked on ``/demo/intervention`` and listed in ``episode.json`` with whether its
sub-goal was completed.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from facet0_ros.commands.tooling import int_in_range, task_selection
from facet0_ros.demos.cli import (
    EVALUATION_SEEDS_FROM,
    MAX_EPISODES,
    add_recording_arguments,
    learned_policy_problem,
    record_plans,
)
from facet0_ros.demos.record import PLAIN, EpisodePlan
from facet0_sim.tasks import TASKS

DEFAULT_SEED = 50_000  # rollout seeds: above the demonstrations' (0) and takeovers' (20000), below evaluation's


def add_parser(subparsers: Any) -> None:
    rollouts = subparsers.add_parser("rollouts", help="record a learned policy's rollouts as bags",
                                     description="Policy rollouts for value-guided refinement, one bag per episode.")
    commands = rollouts.add_subparsers(dest="rollouts_command", metavar="COMMAND", required=True)
    collect = commands.add_parser(
        "collect", help="record rollouts of a learned policy, optionally supervised",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Record rollouts of a learned policy through the cell's own cores, one bag per episode in the "
                    "layout of `facet0 demos record` (<task>_<seed>/ and its episode.json). With --intervene the "
                    "scripted expert supervises: it takes over where the rollout leaves a sub-goal's envelope "
                    "(params/rollouts/intervention.yaml) and hands back after recovering; each intervention is "
                    "marked on /demo/intervention and listed in episode.json with whether its sub-goal was "
                    "completed. Rerunning the same command resumes.",
        epilog="example: facet0 rollouts collect --policy learned --task all --episodes 40 --intervene "
               "--jobs 2 -o data/rollouts")
    collect.add_argument("--policy", default="learned", help="a learned policy's name (default: learned)")
    collect.add_argument("--task", type=task_selection, required=True, help=f"one of {', '.join(TASKS.names())} or all")
    collect.add_argument("--episodes", type=int_in_range("--episodes", 1, MAX_EPISODES), required=True,
                         help="episodes per task; episode i has seed SEED + i")
    collect.add_argument("--seed", type=int_in_range("--seed", 0, EVALUATION_SEEDS_FROM - 1), default=DEFAULT_SEED,
                         help=f"seed of each task's first episode, [0, {EVALUATION_SEEDS_FROM - 1}] "
                              f"(default {DEFAULT_SEED}; evaluation seeds start at {EVALUATION_SEEDS_FROM})")
    collect.add_argument("--intervene", action="store_true",
                         help="the scripted expert takes over where the rollout leaves a sub-goal's envelope")
    add_recording_arguments(collect)
    collect.set_defaults(func=run_collect, mode=PLAIN)
    label = commands.add_parser(
        "label", help="the judge's labels of recorded episodes: returns, contact, supervised share",
        description="Label every episode bag in a folder (rollouts or demonstrations) on its data timeline: the "
                    "step reward r_t (params/refine/reward.yaml), the contact regime from the wrist wrench "
                    "(params/refine/credit.yaml) and the ticks the supervisor drove; print them per task.")
    label.add_argument("folder", type=Path, help="a folder of episode bags (facet0 rollouts collect, demos record)")
    label.add_argument("--params-dir", default="", help="folder of params files (default: the shipped params/)")
    label.set_defaults(func=run_label)


def _check(args: argparse.Namespace) -> str | None:
    if args.seed + args.episodes > EVALUATION_SEEDS_FROM:
        return (f"--seed {args.seed} + --episodes {args.episodes} reaches the evaluation seeds (from "
                f"{EVALUATION_SEEDS_FROM}); rollout seeds must stay below them")
    if not 1.0 <= args.timeout <= 600.0:
        return f"--timeout = {args.timeout} s out of range [1, 600]"
    return learned_policy_problem("--policy", args.policy)


def run_collect(args: argparse.Namespace) -> int:
    problem = _check(args)
    if problem:
        print(f"facet0 rollouts collect: error: {problem}", file=sys.stderr)
        return 2
    plans = [EpisodePlan(task, args.seed + i, False, rollout=args.policy, intervene=args.intervene)
             for task in args.task for i in range(args.episodes)]
    return record_plans(plans, args, unit="rollouts")


def run_label(args: argparse.Namespace) -> int:
    from facet0_policy.data.bag import read_episode  # noqa: PLC0415 (bags and the dataset code: only when labelling)
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415 (as above)
    from facet0_policy.data.sampling import cut_episode  # noqa: PLC0415 (as above)
    from facet0_policy.refine.credit import CreditConfig  # noqa: PLC0415 (as above)
    from facet0_policy.refine.labels import label_episode  # noqa: PLC0415 (as above)
    from facet0_policy.refine.reward import RewardConfig  # noqa: PLC0415 (as above)
    from facet0_ros.demos.record import EPISODE_FILE  # noqa: PLC0415 (as above)
    from msg_schemas.share import params_dir  # noqa: PLC0415 (as above)

    folder = Path(args.params_dir) if args.params_dir else params_dir()
    reward = RewardConfig.load(folder / "refine" / "reward.yaml")
    credit = CreditConfig.load(folder / "refine" / "credit.yaml")
    bags = sorted(p for p in args.folder.iterdir() if (p / EPISODE_FILE).is_file()) if args.folder.is_dir() else []
    if not bags:
        print(f"facet0 rollouts label: error: no episode bags (with {EPISODE_FILE}) in {args.folder}", file=sys.stderr)
        return 2
    rows: dict[str, list[tuple[bool, float, float, float]]] = {}
    for bag in bags:
        episode = read_episode(bag)
        labels = label_episode(episode, cut_episode(episode, SampleConfig.from_params()), reward, credit)
        rows.setdefault(episode.task, []).append((episode.success, labels.episode_return,
                                                  float(labels.in_contact.mean()), float(labels.intervened.mean())))
    print(f"{'task':<6} {'episodes':>8} {'success':>8} {'return':>8} {'contact %':>9} {'supervised %':>12}")
    for task, values in rows.items():
        success, returns, contact, supervised = (np.array(column, float) for column in zip(*values))
        print(f"{task:<6} {len(values):>8} {int(success.sum()):>8} {returns.mean():>8.2f} {100 * contact.mean():>9.1f} "
              f"{100 * supervised.mean():>12.1f}")
    return 0
