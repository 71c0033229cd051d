"""The model's view of a built dataset: samples as model inputs (:class:`ModelSamples`) and the mixture pyramid's
per-sample weights (:func:`mixture_weights`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from torch.utils.data import Dataset

from facet0_policy.data.loader import SampleDataset, to_tensors
from facet0_policy.interface import Normalizer
from facet0_policy.model.config import EncoderConfig
from facet0_policy.model.inputs import sample_features
from facet0_policy.model.vocab import Tokenizer
from facet0_policy.train.config import TIERS
from facet0_sim.tasks.spec import CONTACT_CRITICAL_VERBS


@dataclass(frozen=True)
class StateNoise:
    """A Gaussian offset on the TCP position of a sample's state (TrainConfig.state_noise_m).

    Drawn from torch's generator, which the DataLoader seeds per worker from the training seed.

    Args:
        std_m: m, the offset's std per axis (clipped at 3 std).
        probability: the share of samples that get one.
    """

    std_m: float
    probability: float

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """(7,) ``state`` with the offset added to [x y z] (a copy), or ``state`` itself when not drawn."""
        if self.std_m <= 0.0 or float(torch.rand(())) >= self.probability:
            return state
        offset = (torch.randn(3, dtype=torch.float64) * self.std_m).clamp(-3 * self.std_m, 3 * self.std_m)
        noisy = state.copy()
        noisy[:3] += offset.numpy()
        return noisy


class ModelSamples(Dataset):
    """One split of a dataset as model inputs and targets (tensors), decoding only the views the model reads.

    Args:
        root: the dataset directory.
        split: "train" or "val".
        config: the model's encoder configuration (views, image size).
        normalizer: the statistics the model is trained with.
        tokenizer: over the model's vocabulary.
        lengths: instruction_length, max_subgoals, answer_length of the model.
        action_target: what a target row's pose is (facet0_policy.data.sampling.sample_window).
        state_noise: the offset on the state's position (the state input and the relative target both read
            the offset position), or None.
    """

    def __init__(self, root: Path, split: str, config: EncoderConfig, normalizer: Normalizer, tokenizer: Tokenizer,
                 lengths: Mapping[str, int], action_target: str = "commanded",
                 state_noise: StateNoise | None = None) -> None:
        self.samples = SampleDataset(root, split, images=False, action_target=action_target)
        self.config, self.normalizer, self.tokenizer, self.lengths = config, normalizer, tokenizer, dict(lengths)
        self.state_noise = state_noise

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.samples.sample(index)
        episode, tick = self.samples.locate(index)
        sample["images"] = {v: episode.image_at(v, tick) for v in self.config.views}
        if self.state_noise is not None:
            sample["state"] = self.state_noise(sample["state"])
        return to_tensors(sample_features(self.config, self.normalizer, self.tokenizer, sample, **self.lengths))


def sample_tiers(samples: SampleDataset) -> np.ndarray:
    """(N,) the mixture tier index of every sample: recovery for a perturbed episode's samples, else precision
    for a contact-critical sub-goal's, else fundamental."""
    tiers = []
    for episode in samples.episodes:
        accepted = episode.timeline.accepted
        if episode.info.get("perturbations", 0):
            tiers.append(np.full(accepted.size, TIERS.index("recovery")))
            continue
        chain = episode.info["subgoals"]
        precise = np.array([verb in CONTACT_CRITICAL_VERBS for verb, _ in chain] + [False])
        goals = episode.timeline.subgoal_index[accepted]
        tiers.append(np.where(precise[np.where(goals >= 0, goals, len(chain))], TIERS.index("precision"),
                              TIERS.index("fundamental")))
    return np.concatenate(tiers) if tiers else np.zeros(0, np.int64)


def mixture_weights(tiers: np.ndarray, mixture: Mapping[str, float]) -> np.ndarray:
    """(N,) sampling weights: each tier's weight shared equally by its samples (a tier without samples gets none)."""
    weights = np.zeros(tiers.size)
    for index, tier in enumerate(TIERS):
        members = tiers == index
        if members.any():
            weights[members] = mixture.get(tier, 0.0) / members.sum()
    if not weights.sum() > 0:
        raise ValueError(f"mixture {dict(mixture)}: no sample has a tier with weight > 0 "
                         f"(samples per tier: {dict(zip(TIERS, np.bincount(tiers, minlength=3).tolist()))})")
    return weights / weights.sum()
