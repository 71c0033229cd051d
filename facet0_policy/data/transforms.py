"""Training-side transforms: the chunk relative to the current position, and the Normalizer fitted on the training
split.

The store keeps physical, absolute quantities. :class:`RelativeChunk` re-expresses a sample's
(H, 13) target as (H, 16) rows ``[p_k - p_t (3, m, base frame) | first two columns of R_k (6, the
continuous 6-D rotation, base frame) | gripper (1) | wrench (6, N, N·m)]``, where p_t is the sample's
TCP position; :func:`absolute_chunk` is its exact inverse (Gram–Schmidt, then log3). The absolute
rotation vector jumps where the tool points straight down (|r| near pi); the 6-D rotation does not.
By default (``rotation="absolute"``) the rotation stays absolute, not relative to the current one: with
labels that are the targets a timed script executed, a relative rotation has nothing to anchor it, and in
closed loop its errors compound into a drift of the tool's yaw (seen with the first trained policy), while
those demonstrations hold the tool in a few absolute orientations. ``rotation="relative"`` expresses each
row's rotation as ``R_k R_t^T`` (base frame), as the positions are offsets: for labels that are a function
of the observed state (the planner's), where a rotate's 3.4° rows are a tenth of a standard deviation of the
absolute rotation (a student stalled 5° short of the CPU's yaw) and the goal is in what the model observes.
:func:`fit_normalizer` fits per-column stats (for the chunk, per row as well) on the valid entries only
(action columns under ``action_mask``, wrench columns under ``wrench_mask``, history under its mask).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from facet0_policy.interface import EXECUTABLE_COLUMNS, FieldStats, Normalizer, exp3, log3
from facet0_policy.interface.normalization import group_field

OFFSET_PART = slice(0, 3)  # the position offset p_k - p_t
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


CHUNK_ROTATIONS = ("absolute", "relative")  # a relative chunk's rotation: R_k, or R_k R_t^T (see the module doc)


def relative_chunk(state: np.ndarray, chunk: np.ndarray, rotation: str = "absolute") -> np.ndarray:
    """(H, 16) the chunk's positions relative to the position in ``state``, its rotations in 6-D.

    Args:
        state: (7,) [x y z, rx ry rz, opening], the current kinematic state.
        chunk: (H, 13) absolute rows [x y z, rx ry rz, gripper | wrench].
        rotation: "absolute" (R_k) or "relative" (R_k R_t^T, R_t the state's).
    """
    rotations = exp3(chunk[:, 3:6])
    if _relative_rotation(rotation):
        rotations = rotations @ exp3(state[3:6]).T
    return np.concatenate([chunk[:, :3] - state[:3], _six_d(rotations), chunk[:, 6:7], chunk[:, EXECUTABLE_COLUMNS:]],
                          axis=1)


def absolute_chunk(state: np.ndarray, relative: np.ndarray, rotation: str = "absolute") -> np.ndarray:
    """(H, 13) the absolute chunk of :func:`relative_chunk`'s output (its inverse).

    Args:
        state: (7,) the kinematic state the chunk is relative to.
        relative: (H, 16).
        rotation: how ``relative`` holds the rotation (:data:`CHUNK_ROTATIONS`).
    """
    rotations = _from_six_d(relative[:, 3:9])
    if _relative_rotation(rotation):
        rotations = rotations @ exp3(state[3:6])
    return np.concatenate([relative[:, :3] + state[:3], log3(rotations), relative[:, 9:10], relative[:, WRENCH_PART]],
                          axis=1)


def _relative_rotation(rotation: str) -> bool:
    if rotation not in CHUNK_ROTATIONS:
        raise ValueError(f"chunk rotation {rotation!r}, allowed {CHUNK_ROTATIONS}")
    return rotation == "relative"


@dataclass(frozen=True)
class RelativeChunk:
    """Sample transform: ``target`` (H, 13) -> (H, 16) relative to the sample's state (masks unchanged).

    Args:
        rotation: :data:`CHUNK_ROTATIONS`.
    """

    rotation: str = "absolute"

    def __call__(self, sample: dict[str, Any]) -> dict[str, Any]:
        return {**sample, "target": relative_chunk(sample["state"], sample["target"], self.rotation)}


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
                "target": n.normalize("relative_chunk", sample["target"], sample.get("verb"))}


def denormalize_chunk(normalizer: Normalizer, state: np.ndarray, output: np.ndarray,
                      verb: str | None = None, rotation: str = "absolute") -> np.ndarray:
    """(H, 13) absolute chunk (physical units) of a model's normalised relative output (H, 16).

    Args:
        normalizer: the one the model was trained with.
        state: (7,) the physical kinematic state of the observation.
        output: (H, 16) normalised relative rows.
        verb: the sub-goal's verb (its own chunk stats where the normalizer has them).
        rotation: how the model's rows hold the rotation (its config's ``chunk_rotation``).
    """
    return absolute_chunk(state, normalizer.denormalize("relative_chunk", output, verb), rotation)


def fit_normalizer(root: Path, split: str = "train", max_samples: int = 20000, seed: int = 0,
                   per_row: bool = True, min_row_samples: int = 100, action_target: str = "commanded",
                   centre_offsets: bool = True, per_verb: bool = False, rotation: str = "absolute") -> Normalizer:
    """Stats of the state, the valid wrench history and the valid relative target entries of a split.

    Args:
        root: the dataset directory.
        split: the split to fit on (the training split).
        max_samples: at most this many samples, drawn without replacement by ``seed``.
        seed: the draw's seed.
        per_row: the relative chunk's stats per row (H, 16) instead of pooled over the rows (16,). Pooled,
            the far rows' spread (offsets of ~0.1 m at row 49) sets the scale, and an error of 10 mm in
            the rows the arm executes next costs a tenth of a standard deviation; per row, each row is
            scaled by its own spread.
        min_row_samples: a row with fewer valid entries keeps the pooled stats.
        action_target: what a target row's pose is (facet0_policy.data.sampling.sample_window).
        centre_offsets: the position offsets centred on their mean; False: scaled about 0 (their RMS), so
            the normalised 0 a model falls back on where it is unsure means "stay", not the data's mean
            motion (which is 2-7 mm forward and 4-12 mm down in the rows a 0.5 s horizon executes).
        per_verb: also the relative chunk's stats of each sub-goal verb with ``min_row_samples`` samples or more
            (``relative_chunk@VERB``), each std at least ROW_STD_FLOOR of the stats over all verbs. Pooled over
            the verbs, a pick's and a press's spread (row 0: 2-4 mm) sets the scale, and the 0.5 mm an align
            still has to correct, or a place's 0.1 mm rows, cost a tenth of a standard deviation or less.
        rotation: how the relative chunk holds the rotation (:data:`CHUNK_ROTATIONS`).
    """
    from facet0_policy.data.loader import SampleDataset  # noqa: PLC0415 (torch, only when a normalizer is fitted)

    dataset = SampleDataset(root, split, images=False, action_target=action_target)
    if len(dataset) == 0:
        raise ValueError(f"fit_normalizer: split {split!r} of {root} has no samples")
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(dataset), size=min(max_samples, len(dataset)), replace=False)
    samples = [RelativeChunk(rotation)(dataset.sample(int(i))) for i in np.sort(picks)]
    states = np.stack([s["state"] for s in samples])
    history = np.concatenate([s["wrench_history"][s["wrench_history_mask"]] for s in samples]).reshape(-1, 6)
    targets = np.stack([s["target"] for s in samples])
    action_mask = np.stack([s["action_mask"] for s in samples])
    wrench_mask = np.stack([s["wrench_mask"] for s in samples])
    chunk_stats = {"relative_chunk": _relative_chunk_stats(targets, action_mask, wrench_mask, per_row,
                                                           min_row_samples, centre_offsets)}
    verbs = np.array([s["verb"] for s in samples])
    for verb in sorted(set(verbs.tolist()) if per_verb else ()):
        members = verbs == verb
        valid = min(action_mask[members].any(axis=1).sum(), wrench_mask[members].any(axis=1).sum())
        if verb and valid >= min_row_samples:
            own = _relative_chunk_stats(targets[members], action_mask[members], wrench_mask[members], per_row,
                                        min_row_samples, centre_offsets)
            floor = ROW_STD_FLOOR * chunk_stats["relative_chunk"].std  # a column the verb hardly moves (a pick's
            # tilt: 0.001 in a 6-D column) must not turn a student's tilted wrist into labels 1000 std away
            chunk_stats[group_field("relative_chunk", verb)] = FieldStats(own.mean, np.maximum(own.std, floor))
    return Normalizer({"kinematic_state": FieldStats.from_samples(states),
                       "wrench_history": FieldStats.from_samples(history), **chunk_stats})


def _relative_chunk_stats(targets: np.ndarray, action_mask: np.ndarray, wrench_mask: np.ndarray, per_row: bool,
                          min_row_samples: int, centre_offsets: bool) -> FieldStats:
    """The relative chunk's stats of (N, H, 16) targets (see :func:`fit_normalizer`)."""
    chunk = _chunk_stats(targets, action_mask, wrench_mask)
    if per_row:
        chunk = FieldStats(*_per_row(targets, action_mask, wrench_mask, chunk, min_row_samples))
    return chunk if centre_offsets else offsets_about_zero(chunk)


def _chunk_stats(targets: np.ndarray, action_mask: np.ndarray, wrench_mask: np.ndarray) -> FieldStats:
    """(16,) stats of the valid action and wrench entries of (N, H, 16) targets, pooled over the rows."""
    actions = FieldStats.from_samples(targets[action_mask][:, ACTION_PART])
    wrenches = FieldStats.from_samples(targets[wrench_mask][:, WRENCH_PART])
    return FieldStats(np.concatenate([actions.mean, wrenches.mean]), np.concatenate([actions.std, wrenches.std]))


def offsets_about_zero(stats: FieldStats) -> FieldStats:
    """``stats`` of the relative chunk with the position offsets' mean moved to 0 and their std widened to the
    RMS about 0 (same spread of the data, other origin)."""
    mean, std = stats.mean.copy(), stats.std.copy()
    std[..., OFFSET_PART] = np.sqrt(std[..., OFFSET_PART] ** 2 + mean[..., OFFSET_PART] ** 2)
    mean[..., OFFSET_PART] = 0.0
    return FieldStats(mean, std)


def offsets_centred(stats: FieldStats) -> bool:
    """Whether the relative chunk's position offsets are centred on their mean (see :func:`offsets_about_zero`)."""
    return bool(np.any(stats.mean[..., OFFSET_PART] != 0.0))


ROW_STD_FLOOR = 0.1  # a row's std is at least this fraction of the pooled one: a column constant in one row
# (the gripper's while it holds) must not turn a small deviation in the cell into a huge normalised input


def _per_row(targets: np.ndarray, action_mask: np.ndarray, wrench_mask: np.ndarray,
             pooled: FieldStats, min_samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(H, 16) mean and std per row (valid entries only; the pooled stats where a row has too few; the std
    floored at ROW_STD_FLOOR of the pooled one)."""
    horizon = targets.shape[1]
    mean, std = np.tile(pooled.mean, (horizon, 1)), np.tile(pooled.std, (horizon, 1))
    for row in range(horizon):
        for part, mask in ((ACTION_PART, action_mask[:, row]), (WRENCH_PART, wrench_mask[:, row])):
            if mask.sum() >= min_samples:
                stats = FieldStats.from_samples(targets[mask, row, part])
                mean[row, part] = stats.mean
                std[row, part] = np.maximum(stats.std, ROW_STD_FLOOR * pooled.std[part])
    return mean, std
