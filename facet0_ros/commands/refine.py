"""``facet0 refine``: rounds of value-guided refinement of a learned policy's coarse slot.

Each round: supervised rollouts of the current policy (``facet0 rollouts collect --intervene``), then, on every
round's rollouts so far, the labels, the Action–Wrench critic, contact-selective credit and the credit-weighted
flow-matching update (``facet0_policy.refine.round``), then an evaluation on held-out seeds. The next round rolls
out the refined checkpoint at the update's guidance scale. Everything is kept per round and resumes::

    OUT/configs.json            the refinement configs the rounds ran under
    OUT/round_R/rollouts/       that round's episode bags
    OUT/round_R/...             the round's stages (facet0_policy.refine.round)
    OUT/round_R/evaluation.json the refined policy's held-out trials, per task
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import sys
from pathlib import Path
from typing import Any

from facet0_ros.commands.tooling import format_rate, int_in_range, task_selection
from facet0_ros.demos.cli import EVALUATION_SEEDS_FROM, add_recording_arguments, learned_policy_problem, record_plans
from facet0_ros.demos.record import PLAIN, EpisodePlan
from facet0_sim.tasks import TASKS

DEFAULT_SEED = 60_000  # refinement rollout seeds: above the rollouts' default (50000), below evaluation's
EPILOG = """examples:
  facet0 refine --policy align --task all --rounds 2 --episodes 16 --jobs 2 -o runs/refine/credit
  facet0 refine --policy align --task all --rounds 2 --episodes 16 --variant awr -o runs/refine/awr
"""


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("refine", help="rounds of value-guided refinement of a learned policy",
                                   description=__doc__, epilog=EPILOG,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", default="align", help="the learned policy the first round rolls out (default: "
                                                          "align); its refinement slot is kept")
    parser.add_argument("--task", type=task_selection, required=True, help=f"one of {', '.join(TASKS.names())} or all")
    parser.add_argument("--rounds", type=int_in_range("--rounds", 1, 100), default=1, help="rounds (default: 1)")
    parser.add_argument("--episodes", type=int_in_range("--episodes", 1, 10_000), required=True,
                        help="rollouts per task and round")
    parser.add_argument("--seed", type=int_in_range("--seed", 0, EVALUATION_SEEDS_FROM - 1), default=DEFAULT_SEED,
                        help=f"seed of each task's first rollout in round 0; round R starts at SEED + R * EPISODES "
                             f"(default {DEFAULT_SEED})")
    parser.add_argument("--variant", choices=("credit", "awr", "vision-critic"), default="credit",
                        help="credit (the method), awr (advantage-weighted regression) or vision-critic (a critic "
                             "without the wrench columns); default credit")
    parser.add_argument("--eval-trials", type=int_in_range("--eval-trials", 0, 1000), default=0,
                        help="held-out trials per task after each round, seeds from 100000 (default 0: none)")
    parser.add_argument("--refine-params", type=Path, default=None, metavar="DIR",
                        help="folder of the refinement configs (default: the shipped params/refine)")
    add_recording_arguments(parser)
    parser.set_defaults(func=run, mode=PLAIN)


def run(args: argparse.Namespace) -> int:
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (the presets: only when refining)
    from facet0_policy.refine.round import RefineConfigs, configs_record, refine_round  # noqa: PLC0415 (torch)
    from msg_schemas.share import params_dir  # noqa: PLC0415 (as above)

    logging.basicConfig(level=logging.INFO, format="facet0 refine: %(message)s")
    problem = learned_policy_problem("--policy", args.policy)
    if args.seed + args.rounds * args.episodes > EVALUATION_SEEDS_FROM:
        problem = f"--seed {args.seed} + --rounds x --episodes reaches the evaluation seeds ({EVALUATION_SEEDS_FROM})"
    try:
        configs = RefineConfigs.load(args.refine_params or params_dir() / "refine", args.variant)
    except (ValueError, OSError, KeyError) as error:
        problem = problem or str(error)
    if problem:
        print(f"facet0 refine: error: {problem}", file=sys.stderr)
        return 2
    out: Path = args.output
    out.mkdir(parents=True, exist_ok=True)
    (out / "configs.json").write_text(json.dumps(configs_record(configs), indent=1) + "\n", encoding="utf-8")
    policy = resolve_policy(args.policy)
    start, scale = Path(policy.coarse_checkpoint), None
    for index in range(args.rounds):
        round_dir = out / f"round_{index}"
        code = _collect(args, index, round_dir / "rollouts", start if index else None, scale)
        if code:
            return code
        rollouts = [out / f"round_{k}" / "rollouts" for k in range(index + 1)]
        start = refine_round(round_dir, rollouts, start, configs)
        scale = configs.update.guidance_scale if configs.update.guided else 0.0
        print(f"round {index}: refined coarse checkpoint {start} (guidance_scale {scale:g})", file=sys.stderr)
        if args.eval_trials:
            _evaluate(dataclasses.replace(policy, coarse_checkpoint=str(start), guidance_scale=scale), args,
                      round_dir / "evaluation.json")
    return 0


def _collect(args: argparse.Namespace, index: int, folder: Path, checkpoint: Path | None,
             scale: float | None) -> int:
    first = args.seed + index * args.episodes
    plans = [EpisodePlan(task, first + i, False, rollout=args.policy, intervene=True,
                         checkpoint=str(checkpoint) if checkpoint else "", guidance_scale=scale)
             for task in args.task for i in range(args.episodes)]
    return record_plans(plans, argparse.Namespace(**{**vars(args), "output": folder}), unit=f"round {index}")


def _evaluate(policy: Any, args: argparse.Namespace, path: Path) -> None:
    """The refined policy's held-out trials into ``path`` (kept: a rerun does not evaluate again)."""
    from facet0_ros.commands.cell_check import format_table, run_trials, summarise  # noqa: PLC0415 (the cell: when evaluating)

    if path.is_file():
        return
    seeds = range(EVALUATION_SEEDS_FROM, EVALUATION_SEEDS_FROM + args.eval_trials)
    by_task = run_trials(policy, args.task, seeds, args.jobs)
    summaries = [summarise(task, reports, policy) for task, reports in by_task.items()]
    print(format_table(summaries))
    path.write_text(json.dumps({"policy": policy.report_fields(), "guidance_scale": policy.guidance_scale,
                                "trials": by_task,
                                "success": {s.task: format_rate(s.successes, s.trials) for s in summaries}},
                               indent=1, default=float), encoding="utf-8")
