"""From a trained critic to the policy update's per-sample labels (:class:`SampleLabels`), for the three ways of
weighting the rollouts that the refinement compares (``params/refine/update.yaml``):

- ``credit`` (the paper's): b_t from contact-selective credit, positives trained with the tag, every sample's loss
  weighted by 1 + lambda c_t;
- ``awr`` (advantage-weighted regression, Peng et al. 2019): no tag, each sample weighted by
  min(exp(delta_t / temperature), max_weight), the same credit score delta_t as its advantage;
- the vision-critic baseline is ``credit`` with a critic that does not read the wrench columns (CriticTrainConfig).

A decision's labels hold for the ticks up to the next decision.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from facet0_policy.fields import check_range, load_yaml_config
from facet0_policy.refine.credit import credit_scores, positive_labels
from facet0_policy.refine.transitions import Transitions
from facet0_policy.train.data import SampleLabels

WEIGHTINGS = ("credit", "awr")


@dataclass(frozen=True)
class UpdateConfig:
    """How the rollouts weight the policy update (``params/refine/update.yaml``).

    Args:
        weighting: one of WEIGHTINGS.
        contact_weight: lambda of 1 + lambda c_t, [0, 100] (credit).
        awr_temperature: the advantage's temperature, (0, 100] (awr).
        awr_max_weight: the largest sample weight, [1, 1000] (awr).
        guidance_scale: s the refined policy runs at (the coarse node's guidance_scale), [0, 10] (credit).
        train: TrainConfig fields over the starting checkpoint's own training config (steps, lr, ...), so that the
            model fine-tuned is the one loaded.
    """

    weighting: str = "credit"
    contact_weight: float = 1.0
    awr_temperature: float = 1.0
    awr_max_weight: float = 20.0
    guidance_scale: float = 1.0
    train: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.weighting not in WEIGHTINGS:
            raise ValueError(f"UpdateConfig.weighting = {self.weighting!r}, allowed {WEIGHTINGS}")
        check_range("UpdateConfig", "contact_weight", self.contact_weight, 0.0, 100.0)
        check_range("UpdateConfig", "awr_temperature", self.awr_temperature, 1e-6, 100.0)
        check_range("UpdateConfig", "awr_max_weight", self.awr_max_weight, 1.0, 1000.0)
        check_range("UpdateConfig", "guidance_scale", self.guidance_scale, 0.0, 10.0)
        if not isinstance(self.train, Mapping):
            raise ValueError(f"UpdateConfig.train = {self.train!r}, expected a mapping of TrainConfig fields")

    @classmethod
    def load(cls, path: Path) -> UpdateConfig:
        return load_yaml_config(cls, path)

    @property
    def guided(self) -> bool:
        """The update trains a guided branch (the tag), so the policy runs at guidance_scale."""
        return self.weighting == "credit"


def decision_scores(transitions: Transitions, values: np.ndarray, horizon_ticks: int, stride: int) -> np.ndarray:
    """delta_t^(N) of every decision, per episode, with N = ``horizon_ticks`` / ``stride`` decisions (>= 1)."""
    horizon = max(1, round(horizon_ticks / stride))
    scores = np.zeros(len(transitions))
    for episode in range(len(transitions.episode_ids)):
        rows = transitions.rows_of(episode)
        if len(rows):
            terminal = bool(transitions.done[rows[-1]])
            scores[rows] = credit_scores(transitions.reward[rows], values[rows], horizon, terminal)
    return scores


def sample_labels(transitions: Transitions, scores: np.ndarray, config: UpdateConfig, positive_rate: float,
                  ticks: dict[str, int]) -> SampleLabels:
    """The per-tick labels of every episode (``ticks``: episode id -> its timeline's tick count), each tick taking
    its decision's label."""
    if config.weighting == "credit":
        positive = positive_labels(scores, transitions.in_contact, positive_rate)
        weight = 1.0 + config.contact_weight * transitions.intensity
    else:
        positive = np.zeros(len(scores), bool)
        weight = np.minimum(np.exp(scores / config.awr_temperature), config.awr_max_weight)
    by_tick_positive, by_tick_weight = {}, {}
    for episode, name in enumerate(transitions.episode_ids):
        rows = transitions.rows_of(episode)
        count = ticks[str(name)]
        decision = np.searchsorted(transitions.tick[rows], np.arange(count), side="right") - 1
        owner = rows[np.clip(decision, 0, len(rows) - 1)] if len(rows) else np.zeros(count, np.int64)
        by_tick_positive[str(name)] = positive[owner] if len(rows) else np.zeros(count, bool)
        by_tick_weight[str(name)] = weight[owner] if len(rows) else np.ones(count)
    return SampleLabels(by_tick_positive, by_tick_weight)
