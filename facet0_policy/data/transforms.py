"""Training-side transforms: the chunk relative to the current position, and the Normalizer fitted on the training
split.

The store keeps physical, absolute quantities. :class:`RelativeChunk` re-expresses a sample's
(H, 13) target as (H, 16) rows ``[p_k - p_t (3, m, base frame) | first two columns of R_k (6, the
continuous 6-D rotation, base frame) | gripper (1) | wrench (6, N, N·m)]``, where p_t is the sample's
TCP position; :func:`absolute_chunk` is its exact inverse (Gram–Schmidt, then log3). The absolute
rotation vector jumps where the tool points straight down (|r| near pi); the 6-D rotation does not.
The rotation stays absolute, not relative to the current one: a relative rotation has nothing to
anchor it, and in closed loop its errors compound into a drift of the tool's yaw (seen with the
first trained policy), while the demonstrations hold the tool in a few absolute orientations.
:func:`fit_normalizer` fits per-column stats on the valid entries only (action columns under
``action_mask``, wrench columns under ``wrench_mask``, history under its mask).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from facet0_policy.interface import EXECUTABLE_COLUMNS, FieldStats, Normalizer, exp3, log3

ACTION_PART = slice(0, 10)  # relative columns of the action: offset 3, rotation 6, gripper 1
WRENCH_PART = slice(10, 16)


def _six_d(rotation: np.ndarray) -> np.ndarray:
    """(..., 6) the first two columns of (..., 3, 3), column after column."""
    return np.concatenate([rotation[..., :, 0], rotation[..., :, 1]], axis=-1)


def _from_six_d(six: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the rotation whose first two columns Gram–Schmidt gives from (..., 6)."""
    a, b = six[..., :3], six[..., 3:]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def relative_chunk(state: np.ndarray, chunk: np.ndarray) -> np.ndarray:
    """(H, 16) the chunk's positions relative to the position in ``state``, its rotations in 6-D.

    Args:
        state: (7,) [x y z, rx ry rz, opening], the current kinematic state.
        chunk: (H, 13) absolute rows [x y z, rx ry rz, gripper | wrench].
    """
    rotations = exp3(chunk[:, 3:6])
    return np.concatenate([chunk[:, :3] - state[:3], _six_d(rotations), chunk[:, 6:7], chunk[:, EXECUTABLE_COLUMNS:]],
                          axis=1)


def absolute_chunk(state: np.ndarray, relative: np.ndarray) -> np.ndarray:
    """(H, 13) the absolute chunk of :func:`relative_chunk`'s output (its inverse).

    Args:
        state: (7,) the kinematic state the chunk is relative to.
        relative: (H, 16).
    """
    rotations = _from_six_d(relative[:, 3:9])
    return np.concatenate([relative[:, :3] + state[:3], log3(rotations), relative[:, 9:10], relative[:, WRENCH_PART]],
                          axis=1)


@dataclass(frozen=True)
class RelativeChunk:
    """Sample transform: ``target`` (H, 13) -> (H, 16) relative to the sample's state (masks unchanged)."""

    def __call__(self, sample: dict[str, Any]) -> dict[str, Any]:
        return {**sample, "target": relative_chunk(sample["state"], sample["target"])}


@dataclass(frozen=True)
class Normalize:
    """Sample transform: state, wrench history (masked ticks stay 0) and relative target normalised.

    Args:
        normalizer: with stats for kinematic_state, wrench_history and relative_chunk.
    """

    normalizer: Normalizer

    def __call__(self, sample: dict[str, Any]) -> dict[str, Any]:
        n = self.normalizer
        history = np.where(sample["wrench_history_mask"][:, None],
                           n.normalize("wrench_history", sample["wrench_history"]), 0.0)
        return {**sample, "state": n.normalize("kinematic_state", sample["state"]), "wrench_history": history,
                "target": n.normalize("relative_chunk", sample["target"])}


def denormalize_chunk(normalizer: Normalizer, state: np.ndarray, output: np.ndarray) -> np.ndarray:
    """(H, 13) absolute chunk (physical units) of a model's normalised relative output (H, 16).

    Args:
        normalizer: the one the model was trained with.
        state: (7,) the physical kinematic state of the observation.
        output: (H, 16) normalised relative rows.
    """
    return absolute_chunk(state, normalizer.denormalize("relative_chunk", output))


def fit_normalizer(root: Path, split: str = "train", max_samples: int = 20000, seed: int = 0) -> Normalizer:
    """Stats of the state, the valid wrench history and the valid relative target entries of a split.

    Args:
        root: the dataset directory.
        split: the split to fit on (the training split).
        max_samples: at most this many samples, drawn without replacement by ``seed``.
        seed: the draw's seed.
    """
    from facet0_policy.data.loader import SampleDataset  # noqa: PLC0415 (torch, only when a normalizer is fitted)

    dataset = SampleDataset(root, split, images=False)
    if len(dataset) == 0:
        raise ValueError(f"fit_normalizer: split {split!r} of {root} has no samples")
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(max_samples, len(dataset)), replace=False)
    samples = [RelativeChunk()(dataset.sample(int(i))) for i in np.sort(picks)]
    states = np.stack([s["state"] for s in samples])
    history = np.concatenate([s["wrench_history"][s["wrench_history_mask"]] for s in samples]).reshape(-1, 6)
    actions = np.concatenate([s["target"][s["action_mask"], ACTION_PART] for s in samples]).reshape(-1, 10)
    wrenches = np.concatenate([s["target"][s["wrench_mask"], WRENCH_PART] for s in samples]).reshape(-1, 6)
    action_stats, wrench_stats = FieldStats.from_samples(actions), FieldStats.from_samples(wrenches)
    chunk = FieldStats(np.concatenate([action_stats.mean, wrench_stats.mean]),
                       np.concatenate([action_stats.std, wrench_stats.std]))
    return Normalizer({"kinematic_state": FieldStats.from_samples(states),
                       "wrench_history": FieldStats.from_samples(history), "relative_chunk": chunk})
