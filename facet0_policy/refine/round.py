"""One round of value-guided refinement after its rollouts are recorded: label, train the critic, credit, update.

A round folder holds, each stage's output written once it is complete, so that rerunning a round resumes at the
first stage without one::

    ROUND/dataset/          the rollouts (all of the rounds so far) as a dataset, failed trials kept
    ROUND/transitions.npz   the critic's transitions under the round's starting policy
    ROUND/critic/           the trained critic and critic_log.csv
    ROUND/labels.npz        the policy update's per-sample labels (SampleLabels)
    ROUND/policy/           the fine-tuned coarse policy (a training run: checkpoint/ is what the next round starts
                            from and what ships)
    ROUND/summary.json      what each stage measured

The configs are ``params/refine/{reward,credit,critic,update}.yaml``; the update's ``train`` fields override the
starting checkpoint's own training config, so that the model fine-tuned is the one loaded.
"""
from __future__ import annotations

import csv
import json
import logging
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.store import Manifest
from facet0_policy.model.inputs import REQUIRED_STATS
from facet0_policy.refine.credit import CreditConfig
from facet0_policy.refine.reward import RewardConfig
from facet0_policy.refine.transitions import Transitions, build_transitions, representations
from facet0_policy.refine.update import UpdateConfig, decision_scores, sample_labels
from facet0_policy.refine.value import CriticTrainConfig, load_critic, proposed_q, save_critic, train_critic, values
from facet0_policy.train.config import TrainConfig
from facet0_policy.train.data import SampleLabels

_LOG = logging.getLogger("facet0.refine")
VARIANTS = ("credit", "awr", "vision-critic")  # the refinement and its two baselines on the same rollouts


@dataclass(frozen=True)
class RefineConfigs:
    """Every config of a round: ``params/refine/{reward,credit,critic,update}.yaml``."""

    reward: RewardConfig
    credit: CreditConfig
    critic: CriticTrainConfig
    update: UpdateConfig

    @classmethod
    def load(cls, folder: Path, variant: str = "credit") -> RefineConfigs:
        """The configs in ``folder`` (``params/refine``) for ``variant`` (one of VARIANTS): ``awr`` weights by the
        advantage, ``vision-critic`` trains a critic that does not read the wrench columns."""
        if variant not in VARIANTS:
            raise ValueError(f"refinement variant {variant!r}, allowed {VARIANTS}")
        folder = Path(folder)
        update, critic = UpdateConfig.load(folder / "update.yaml"), CriticTrainConfig.load(folder / "critic.yaml")
        if variant == "awr":
            update = replace(update, weighting="awr")
        if variant == "vision-critic":
            critic = replace(critic, read_wrench=False)
        return cls(RewardConfig.load(folder / "reward.yaml"), CreditConfig.load(folder / "credit.yaml"), critic,
                   update)

    @property
    def variant(self) -> str:
        if self.update.weighting == "awr":
            return "awr"
        return "credit" if self.critic.read_wrench else "vision-critic"


def update_train_config(checkpoint: Path, overrides: Mapping[str, Any], source: str = "update.yaml train"
                        ) -> TrainConfig:
    """A fine-tune's TrainConfig: the checkpoint's own training config with ``overrides`` (from ``source``,
    named in errors) applied."""
    own = load_checkpoint(checkpoint, kind="coarse", required_stats=REQUIRED_STATS).train_config
    return TrainConfig.from_dict({**own, **overrides}, f"{checkpoint} train config + {source}")


def refine_round(round_dir: Path, rollouts: Sequence[Path], start: Path, configs: RefineConfigs,
                 progress: bool = True) -> Path:
    """Run (or resume) the round in ``round_dir`` on the rollout folders ``rollouts`` from the coarse checkpoint
    ``start``; the refined coarse checkpoint's folder."""
    round_dir.mkdir(parents=True, exist_ok=True)
    summary_path = round_dir / "summary.json"
    summary: dict[str, Any] = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    summary.update(start=str(start), rollouts=[str(p) for p in rollouts], variant=configs.variant)

    def save() -> None:
        summary_path.write_text(json.dumps(summary, indent=1, default=float) + "\n", encoding="utf-8")

    dataset = round_dir / "dataset"
    report = build_dataset(rollouts, dataset, BuildOptions(config=SampleConfig.from_params(), include_failed=True,
                                                           val_fraction=0.1), progress=_bar(progress, "dataset"))
    summary["dataset"] = {"episodes": len(Manifest.load(dataset).built()), "built": len(report.built),
                          "skipped": report.skipped}
    checkpoint = load_checkpoint(start, kind="coarse", required_stats=REQUIRED_STATS)
    transitions_path = round_dir / "transitions.npz"
    if not transitions_path.is_file():
        built = build_transitions(dataset, checkpoint, configs.reward, configs.credit, configs.critic.stride,
                                  configs.critic.proposals, progress=_bar(progress, "encode"),
                                  read_wrench=configs.critic.read_wrench)
        built.save(transitions_path)
    transitions = Transitions.load(transitions_path)
    summary["transitions"] = describe_transitions(transitions)
    critic_dir = round_dir / "critic"
    if not (critic_dir / "critic.safetensors").is_file():
        critic, log = train_critic(transitions, configs.critic, progress=_bar(progress, "critic"))
        save_critic(critic, critic_dir)
        _write_log(critic_dir / "critic_log.csv", log)
    critic = load_critic(critic_dir)
    value = values(critic, transitions)
    summary["critic"] = describe_critic(transitions, value, proposed_q(critic, transitions))
    labels_path = round_dir / "labels.npz"
    scores = decision_scores(transitions, value, configs.credit.credit_horizon, configs.critic.stride)
    if not labels_path.is_file():
        ticks = {e.id: e.timeline.ticks for e in _episodes(dataset)}
        sample_labels(transitions, scores, configs.update, configs.credit.positive_rate, ticks).save(labels_path)
    summary["labels"] = describe_labels(transitions, scores, configs)
    save()
    from facet0_policy.train.trainer import Trainer  # noqa: PLC0415 (the training loop: only for the update stage)

    train_config = update_train_config(start, configs.update.train)
    refined = Trainer(train_config, dataset, round_dir / "policy", init=start, progress=progress,
                      labels=SampleLabels.load(labels_path)).run()
    summary["policy"] = {"checkpoint": str(refined), "steps": train_config.steps,
                         "guidance_scale": configs.update.guidance_scale if configs.update.guided else 0.0}
    summary["bottleneck"] = _freeze_bottleneck(dataset, refined)
    save()
    return refined


def _freeze_bottleneck(dataset: Path, refined: Path) -> dict[str, Any]:
    """E_z fitted on the refined model's h^c over the round's data and saved, frozen, beside its checkpoint
    (``facet0 adapt`` reads it and trains the local actor alone); what it did."""
    from facet0_policy.adapt.actor import FacetBottleneck, LocalActorConfig, parameter_count  # noqa: PLC0415
    from facet0_policy.adapt.train import FROZEN_BOTTLENECK, save_frozen_bottleneck, train_bottleneck  # noqa: PLC0415
    from msg_schemas.share import params_dir  # noqa: PLC0415

    checkpoint = load_checkpoint(refined, kind="coarse")
    config = replace(LocalActorConfig.load(params_dir() / "adapt" / "local_actor.yaml"),
                     representation_width=int(checkpoint.model_config["width"]))
    if not (refined / FROZEN_BOTTLENECK).is_file():
        h = representations(dataset, checkpoint)
        save_frozen_bottleneck(train_bottleneck(h, config), refined)
    return {"file": str(refined / FROZEN_BOTTLENECK), "facet_width": config.facet_width,
            "parameters": parameter_count(FacetBottleneck(config.representation_width, config.facet_width))}


def _episodes(dataset: Path) -> list:
    from facet0_policy.data.loader import SampleDataset  # noqa: PLC0415 (torch: only here)

    return SampleDataset(dataset, "all", images=False).episodes


def _bar(enabled: bool, desc: str) -> Any:
    if not enabled:
        return None
    from tqdm import tqdm  # noqa: PLC0415 (only with a bar)

    return lambda iterable: tqdm(iterable, desc=desc, dynamic_ncols=True, mininterval=1.0)


def _write_log(path: Path, rows: list[dict[str, float]]) -> None:
    keys = sorted({k for row in rows for k in row}, key=lambda k: (k != "step", k))
    with open(path, "w", newline="", encoding="utf-8") as stream:
        writer = csv.DictWriter(stream, keys)
        writer.writeheader()
        writer.writerows(rows)


def describe_transitions(transitions: Transitions) -> dict[str, Any]:
    """The round's data in a few figures: decisions, episodes, returns, contact and supervised shares."""
    returns = [float(transitions.reward[transitions.rows_of(e)].sum()) for e in range(len(transitions.episode_ids))]
    return {"decisions": len(transitions), "episodes": len(transitions.episode_ids),
            "terminal_episodes": int(transitions.done.sum()),
            "mean_return": float(np.mean(returns)) if returns else 0.0,
            "contact_share": float(transitions.in_contact.mean()) if len(transitions) else 0.0,
            "supervised_share": float(transitions.intervened.mean()) if len(transitions) else 0.0}


def describe_critic(transitions: Transitions, value: np.ndarray, q_applied: np.ndarray) -> dict[str, Any]:
    """How V tracks the returns to go: their correlation, and V against Q of the applied proposal."""
    to_go = np.zeros(len(transitions))
    for episode in range(len(transitions.episode_ids)):
        rows = transitions.rows_of(episode)
        to_go[rows] = np.cumsum(transitions.reward[rows][::-1])[::-1]
    correlation = float(np.corrcoef(value, to_go)[0, 1]) if len(value) > 2 and np.std(to_go) > 0 else float("nan")
    return {"value_mean": float(value.mean()) if len(value) else 0.0, "return_to_go_mean": float(to_go.mean())
            if len(to_go) else 0.0, "value_return_correlation": correlation,
            "q_applied_minus_value": float((q_applied - value).mean()) if len(value) else 0.0}


def describe_labels(transitions: Transitions, scores: np.ndarray, configs: RefineConfigs) -> dict[str, Any]:
    """The positives' share overall, in contact and under supervision (credit), or the weights' spread (awr)."""
    from facet0_policy.refine.credit import positive_labels  # noqa: PLC0415 (as sample_labels draws them)

    if not len(scores):
        return {}
    positive = positive_labels(scores, transitions.in_contact, configs.credit.positive_rate)
    contact = transitions.in_contact
    out = {"positive_share": float(positive.mean()), "contact_share": float(contact.mean()),
           "positive_contact_share": float(positive[contact].mean()) if contact.any() else 0.0,
           "positives_supervised_share": float(transitions.intervened[positive].mean()) if positive.any() else 0.0,
           "score_mean": float(scores.mean())}
    if configs.update.weighting == "awr":
        weight = np.minimum(np.exp(scores / configs.update.awr_temperature), configs.update.awr_max_weight)
        out.update(weight_mean=float(weight.mean()), weight_max=float(weight.max()))
    return out


def configs_record(configs: RefineConfigs) -> dict[str, Any]:
    """The configs as plain data (what the CLI writes beside the rounds)."""
    return {"reward": asdict(configs.reward), "credit": asdict(configs.credit), "critic": asdict(configs.critic),
            "update": {**asdict(configs.update), "train": dict(configs.update.train)}}
