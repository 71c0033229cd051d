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
from facet0_policy.data.store import StoredEpisode
from facet0_policy.interface import Normalizer
from facet0_policy.model.config import ACTION_WIDTH, EncoderConfig
from facet0_policy.model.inputs import sample_features
from facet0_policy.model.vocab import Tokenizer, tagged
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


@dataclass(frozen=True)
class SampleLabels:
    """Value refinement's per-tick labels of a dataset's episodes, by episode id, on each episode's timeline ticks.

    Args:
        positive: episode id -> (T,) bool, b_t: the frame trains the guided branch (its instruction tagged).
        weight: episode id -> (T,) float, the sample's loss factor (1 + lambda c_t; AWR's advantage weight).
    """

    positive: Mapping[str, np.ndarray]
    weight: Mapping[str, np.ndarray]

    def save(self, path: Path) -> None:
        arrays = {f"positive/{k}": np.asarray(v, bool) for k, v in self.positive.items()}
        arrays.update({f"weight/{k}": np.asarray(v, np.float32) for k, v in self.weight.items()})
        np.savez_compressed(path, **arrays)

    @classmethod
    def load(cls, path: Path) -> SampleLabels:
        with np.load(path) as arrays:
            split = {kind: {name.split("/", 1)[1]: arrays[name] for name in arrays.files
                            if name.startswith(f"{kind}/")} for kind in ("positive", "weight")}
        return cls(**split)

    def at(self, episode: str, tick: int) -> tuple[bool, float]:
        """(b_t, weight) of ``episode``'s tick (KeyError naming an episode the labels do not cover)."""
        if episode not in self.weight:
            raise KeyError(f"value-refinement labels: no labels for episode {episode!r} "
                           f"({len(self.weight)} episodes labelled); label the dataset it was built from")
        return bool(self.positive[episode][tick]), float(self.weight[episode][tick])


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
        labels: value refinement's labels (each sample then has a ``weight``, and a positive one its instruction
            tagged with probability ``tag_probability``), or None.
        target_clip: rows whose normalised action (wrench) columns reach beyond it train no action (wrench)
            term; 0: none (TrainConfig.target_clip).
    """

    def __init__(self, root: Path, split: str, config: EncoderConfig, normalizer: Normalizer, tokenizer: Tokenizer,
                 lengths: Mapping[str, int], action_target: str = "commanded",
                 state_noise: StateNoise | None = None, labels: SampleLabels | None = None,
                 tag_probability: float = 0.5, target_clip: float = 0.0) -> None:
        self.samples = SampleDataset(root, split, images=False, action_target=action_target)
        self.config, self.normalizer, self.tokenizer, self.lengths = config, normalizer, tokenizer, dict(lengths)
        self.state_noise = state_noise
        self.labels, self.tag_probability, self.target_clip = labels, tag_probability, target_clip

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, index: int) -> dict[str, Any]:
        sample = self.samples.sample(index)
        episode, tick = self.samples.locate(index)
        sample["images"] = {v: episode.image_at(v, tick) for v in self.config.views}
        if self.state_noise is not None:
            sample["state"] = self.state_noise(sample["state"])
        weight = None
        if self.labels is not None:
            positive, weight = self.labels.at(episode.id, tick)
            if positive and float(torch.rand(())) < self.tag_probability:
                sample["instruction"] = tagged(sample["instruction"])
            elif positive and self.tag_probability < 1.0:  # the unguided branch sees a positive at its full weight
                weight = weight / (1.0 - self.tag_probability)
        features = sample_features(self.config, self.normalizer, self.tokenizer, sample, **self.lengths)
        if self.target_clip > 0:
            clip_rows(features, self.target_clip)
        if weight is not None:
            features["weight"] = np.array(weight, np.float32)
        return to_tensors(features)


def clip_rows(features: dict[str, np.ndarray], clip: float) -> None:
    """Clear the action (wrench) mask of the target rows whose normalised action (wrench) columns reach beyond
    ``clip``, in place."""
    target = np.abs(features["target"])
    features["action_mask"] = features["action_mask"] & (target[:, :ACTION_WIDTH].max(1) <= clip)
    features["wrench_mask"] = features["wrench_mask"] & (target[:, ACTION_WIDTH:].max(1) <= clip)


def tick_verbs(episode: StoredEpisode) -> np.ndarray:
    """(accepted ticks,) the verb of the sub-goal in force at each of the episode's samples ("" before the first)."""
    verbs = np.array([verb for verb, _ in episode.info["subgoals"]] + [""])
    goals = episode.timeline.subgoal_index[episode.timeline.accepted]
    return verbs[np.where(goals >= 0, goals, len(verbs) - 1)]


def sample_tiers(samples: SampleDataset) -> np.ndarray:
    """(N,) the mixture tier index of every sample: recovery for a perturbed episode's samples, else precision
    for a contact-critical sub-goal's, else fundamental."""
    tiers = []
    for episode in samples.episodes:
        accepted = episode.timeline.accepted
        if episode.info.get("perturbations", 0):
            tiers.append(np.full(accepted.size, TIERS.index("recovery")))
            continue
        precise = np.isin(tick_verbs(episode), list(CONTACT_CRITICAL_VERBS))
        tiers.append(np.where(precise, TIERS.index("precision"), TIERS.index("fundamental")))
    return np.concatenate(tiers) if tiers else np.zeros(0, np.int64)


def verb_samples(samples: SampleDataset, verb: str, per_task: int, seed: int = 0) -> dict[str, np.ndarray]:
    """task -> up to ``per_task`` indices of ``samples`` taken in a ``verb`` sub-goal, drawn by ``seed``
    (sorted; tasks without such samples left out)."""
    found: dict[str, list[np.ndarray]] = {}
    start = 0
    for episode in samples.episodes:
        verbs = tick_verbs(episode)
        found.setdefault(episode.info["task"], []).append(start + np.flatnonzero(verbs == verb))
        start += verbs.size
    rng = np.random.default_rng(seed)
    picked = {task: np.concatenate(parts) for task, parts in found.items()}
    return {task: np.sort(rng.permutation(indices)[:per_task]) for task, indices in sorted(picked.items())
            if indices.size}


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
