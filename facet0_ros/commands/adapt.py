"""``facet0 adapt``: bounded local adaptation of a learned policy to an unseen part.

Demonstrations of the new part (the scripted expert on the variant), the FACET bottleneck and the local actor
fitted on them (success-filtered behaviour cloning and TD3), then batches of online episodes with the actor in the
refinement slot (exploration noise, the supervisor intervening where an episode leaves a sub-goal's envelope),
each batch followed by more TD3 updates on everything so far; finally the frozen policy and the adapted one on
held-out seeds of the variant. Every stage is kept and a rerun resumes::

    OUT/params/            the shipped params with cell_sim's fixture_params_file set to the variant
    OUT/demos/, OUT/demos_dataset/, OUT/demos.npz
    OUT/actor_0/           the adapted actor after the demonstrations (adapt.json, actor, bottleneck, critics)
    OUT/online_K/, OUT/online_K_dataset/, OUT/online_K.npz, OUT/actor_K+1/
    OUT/evaluation.json    frozen and adapted success on the variant, and the trained-parameter fraction
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import shutil
import sys
from pathlib import Path
from typing import Any

import yaml

from facet0_ros.commands.tooling import format_rate, int_in_range
from facet0_ros.demos.cli import EVALUATION_SEEDS_FROM, add_recording_arguments, learned_policy_problem, record_plans
from facet0_ros.demos.record import PLAIN, EpisodePlan
from facet0_sim.tasks import TASKS

DEMO_SEED, ONLINE_SEED = 70_000, 75_000  # the variant's demonstrations and online episodes (below evaluation's)
LOCAL_ACTOR = "local-actor"
EPILOG = """example:
  facet0 adapt --task ram --variant params/adapt/ram_unseen.yaml --demos 10 --episodes 20 --eval-trials 10 \\
      --jobs 2 -o runs/adapt/ram_unseen
"""


def add_parser(subparsers: Any) -> None:
    parser = subparsers.add_parser("adapt", help="bounded local adaptation to an unseen part", description=__doc__,
                                   epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", choices=TASKS.names(), required=True, help="the task whose part changed")
    parser.add_argument("--variant", type=Path, required=True, metavar="FILE",
                        help="YAML of fixture overrides, the unseen part (e.g. params/adapt/ram_unseen.yaml)")
    parser.add_argument("--policy", default="align", help="the frozen learned policy (default: align)")
    parser.add_argument("--demos", type=int_in_range("--demos", 1, 1000), default=10,
                        help="demonstrations of the new part (default: 10)")
    parser.add_argument("--episodes", type=int_in_range("--episodes", 0, 10_000), default=20,
                        help="online episodes with the actor (default: 20)")
    parser.add_argument("--batch-episodes", type=int_in_range("--batch-episodes", 1, 1000), default=10,
                        help="online episodes between training passes (default: 10)")
    parser.add_argument("--updates", type=int_in_range("--updates", 1, 10**7), default=2000,
                        help="TD3 updates after the demonstrations and after each online batch (default: 2000)")
    parser.add_argument("--exploration", type=float, default=0.1,
                        help="std of the Gaussian noise on the normalised action online, [0, 1] (default: 0.1)")
    parser.add_argument("--eval-trials", type=int_in_range("--eval-trials", 0, 1000), default=10,
                        help="held-out trials of the frozen and the adapted policy on the variant (default: 10)")
    add_recording_arguments(parser)
    parser.set_defaults(func=run, mode=PLAIN)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="facet0 adapt: %(message)s")
    problem = learned_policy_problem("--policy", args.policy)
    if not args.variant.is_file():
        problem = problem or f"--variant {args.variant}: no such file"
    if not 0.0 <= args.exploration <= 1.0:
        problem = problem or f"--exploration {args.exploration}: allowed [0, 1]"
    if problem:
        print(f"facet0 adapt: error: {problem}", file=sys.stderr)
        return 2
    from facet0_policy.presets import resolve_policy  # noqa: PLC0415 (the presets and torch: only when adapting)

    out: Path = args.output
    params = variant_params(out / "params", args.variant.resolve())
    policy = resolve_policy(args.policy)
    demos = [EpisodePlan(args.task, DEMO_SEED + i, False) for i in range(args.demos)]
    code = record_plans(demos, _with(args, output=out / "demos", params_dir=str(params)), unit="demos")
    if code:
        return code
    actor = _fit(out, "demos", policy.coarse_checkpoint, args, demonstrations=True, previous=None)
    for batch in range(math.ceil(args.episodes / args.batch_episodes)):
        first = batch * args.batch_episodes
        count = min(args.batch_episodes, args.episodes - first)
        explore = out / f"actor_{batch}_explore"
        _explorer(actor, explore, args.exploration)
        plans = [EpisodePlan(args.task, ONLINE_SEED + first + i, False, rollout=args.policy, intervene=True,
                             refinement=(LOCAL_ACTOR, str(explore))) for i in range(count)]
        code = record_plans(plans, _with(args, output=out / f"online_{batch}", params_dir=str(params)),
                            unit=f"online {batch}")
        if code:
            return code
        actor = _fit(out, f"online_{batch}", policy.coarse_checkpoint, args, demonstrations=False, previous=actor)
    if args.eval_trials:
        _evaluate(policy, actor, args, out / "evaluation.json")
    return 0


def _with(args: argparse.Namespace, **changes: Any) -> argparse.Namespace:
    return argparse.Namespace(**{**vars(args), **changes})


def variant_params(folder: Path, variant: Path) -> Path:
    """A copy of the shipped params folder whose cell_sim loads ``variant`` as its fixture overrides."""
    from msg_schemas.share import params_dir  # noqa: PLC0415 (the shipped params)

    if not (folder / "cell_sim.yaml").is_file():
        shutil.copytree(params_dir(), folder, dirs_exist_ok=True)
        path = folder / "cell_sim.yaml"
        raw = yaml.safe_load(path.read_text(encoding="utf-8"))
        raw["cell_sim"]["ros__parameters"]["fixture_params_file"] = str(variant)
        path.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
    return folder


def _fit(out: Path, name: str, coarse: str, args: argparse.Namespace, demonstrations: bool,
         previous: Path | None) -> Path:
    """The adapted actor after the episodes in ``out/name``: its data built, then TD3 updates on everything so far
    (the first: the bottleneck fitted and the box taken from the demonstrations)."""
    from facet0_policy.adapt.actor import LocalActor, LocalActorConfig  # noqa: PLC0415 (torch: only when adapting)
    from facet0_policy.adapt.data import AdaptationData, action_box, build_adaptation_data  # noqa: PLC0415
    from facet0_policy.adapt.train import (  # noqa: PLC0415
        AdaptedActor,
        load_frozen_bottleneck,
        load_learner,
        train_actor,
        train_bottleneck,
    )
    from facet0_policy.checkpoint import load_checkpoint  # noqa: PLC0415
    from facet0_policy.data.build import BuildOptions, build_dataset  # noqa: PLC0415
    from facet0_policy.refine.credit import CreditConfig  # noqa: PLC0415
    from facet0_policy.refine.reward import RewardConfig  # noqa: PLC0415
    from msg_schemas.share import params_dir  # noqa: PLC0415

    index = 0 if previous is None else int(previous.name.split("_")[1]) + 1
    folder = out / f"actor_{index}"
    if (folder / "adapt.json").is_file():
        return folder
    refine = params_dir() / "refine"
    data_path = out / f"{name}.npz"
    if not data_path.is_file():
        build_dataset([out / name], out / f"{name}_dataset", BuildOptions(include_failed=not demonstrations))
        build_adaptation_data(out / f"{name}_dataset", load_checkpoint(coarse, kind="coarse"),
                              RewardConfig.load(refine / "reward.yaml"), CreditConfig.load(refine / "credit.yaml"),
                              demonstrations).save(data_path)
    parts = sorted(out.glob("*.npz"), key=lambda p: (p.stem != "demos", p.stem))
    data = AdaptationData.concatenate([AdaptationData.load(p) for p in parts])
    if previous is None:
        config = LocalActorConfig.load(params_dir() / "adapt" / "local_actor.yaml")
        demos = AdaptationData.load(out / "demos.npz")
        frozen = load_frozen_bottleneck(Path(coarse), config)
        if frozen is None:
            print(f"{coarse}: no frozen bottleneck beside it (a facet0 refine round saves one): fitting E_z on the "
                  "demonstrations; it counts among the trained parameters", file=sys.stderr)
        bottleneck = frozen if frozen is not None else train_bottleneck(demos.representation, config)
        adapted = AdaptedActor(config, bottleneck, LocalActor(config), *action_box(demos.applied),
                               coarse_checkpoint=coarse, bottleneck_frozen=frozen is not None)
    else:
        adapted = AdaptedActor.load(previous).with_exploration(0.0)
    learner = load_learner(previous or folder, adapted, seed=index)
    log = train_actor(data, adapted, learner, args.updates, seed=index)
    adapted.save(folder, learner)
    (folder / "train_log.json").write_text(json.dumps(log, indent=1), encoding="utf-8")
    print(f"actor_{index}: {len(data)} ticks ({int(data.behaviour_cloning.sum())} behaviour cloning), "
          f"{args.updates} updates, last losses {log[-1] if log else {}}", file=sys.stderr)
    return folder


def _explorer(actor: Path, folder: Path, std: float) -> None:
    """A copy of the adapted ``actor`` with exploration noise, for collecting online episodes."""
    from facet0_policy.adapt.train import AdaptedActor  # noqa: PLC0415 (torch)

    if not (folder / "adapt.json").is_file():
        AdaptedActor.load(actor).with_exploration(std).save(folder)


def _evaluate(policy: Any, actor: Path, args: argparse.Namespace, path: Path) -> None:
    """The frozen policy and the adapted one on held-out seeds of the variant, and the trained fraction."""
    from facet0_policy.adapt.td3 import trained_fraction  # noqa: PLC0415 (torch)
    from facet0_policy.adapt.train import AdaptedActor  # noqa: PLC0415
    from facet0_policy.checkpoint import load_checkpoint  # noqa: PLC0415
    from facet0_ros.commands.cell_check import format_table, run_trials, summarise  # noqa: PLC0415 (the cell)

    if path.is_file():
        return
    seeds = range(EVALUATION_SEEDS_FROM, EVALUATION_SEEDS_FROM + args.eval_trials)
    variant = str(args.variant.resolve())
    adapted_policy = dataclasses.replace(policy, refinement_backend=LOCAL_ACTOR, refinement_checkpoint=str(actor))
    rows = {}
    for name, candidate in (("frozen", policy), ("adapted", adapted_policy)):
        reports = run_trials(candidate, [args.task], seeds, args.jobs, variant)[args.task]
        summary = summarise(args.task, reports, candidate)
        print(format_table([summary]))
        rows[name] = {"success": format_rate(summary.successes, summary.trials), "trials": reports}
    adapted = AdaptedActor.load(actor)
    coarse = sum(v.numel() for v in load_checkpoint(policy.coarse_checkpoint).state_dict.values())
    fraction = trained_fraction(adapted.trained_modules, [coarse, *adapted.frozen_modules])
    trained = "the local actor" + ("" if adapted.bottleneck_frozen else " and the bottleneck")
    print(f"trained parameters: {100 * fraction:.1f} % of the deployed policy ({trained})", file=sys.stderr)
    path.write_text(json.dumps({**rows, "trained_fraction": fraction, "actor": str(actor)}, indent=1,
                               default=float), encoding="utf-8")
