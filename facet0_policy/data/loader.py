"""The torch side of the store: :class:`SampleDataset` (one training sample per accepted tick) and a DataLoader helper.

A sample is a dict: ``images`` (view -> (H, W, 3) uint8, each view its own size), ``state`` (7,),
``wrench_history`` (K, 6) with ``wrench_history_mask`` (K,), ``target`` (H, 13) with ``action_mask``
and ``wrench_mask`` (H,), all in physical units (a ``transform`` may re-express them first, e.g.
:class:`~facet0_policy.data.transforms.RelativeChunk`), and the labels: ``instruction`` (task level),
``next_instruction``, ``subgoal_index``, ``verb``, ``subgoal_instruction``, ``phase``, ``contact``, ``task``,
``episode``, ``seed``, ``success``, ``time_s``; and ``scene`` (SCENE_WIDTH,) the privileged scene features
where the episode has them (NaN before the first view; facet0_policy.interface.scene).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from facet0_policy.data.sampling import ACTION_TARGETS, next_instruction, sample_window
from facet0_policy.data.store import Manifest, StoredEpisode, episode_dir, split_of

SPLITS = ("train", "val", "all")
Sample = dict[str, Any]


class SampleDataset(Dataset):
    """The samples of one split of a built dataset.

    Args:
        root: the dataset directory.
        split: "train", "val" (by episode id, the build's val_fraction) or "all".
        transform: sample (numpy, float64) -> sample, applied before the conversion to tensors.
        images: decode the frames (False: the numeric part only, e.g. to fit a normalizer).
        action_target: what a target row's pose is (facet0_policy.data.sampling.sample_window).
    """

    def __init__(self, root: Path, split: str = "train", transform: Callable[[Sample], Sample] | None = None,
                 images: bool = True, action_target: str = "commanded") -> None:
        if split not in SPLITS:
            raise ValueError(f"SampleDataset.split = {split!r}, allowed {SPLITS}")
        if action_target not in ACTION_TARGETS:
            raise ValueError(f"SampleDataset.action_target = {action_target!r}, allowed {ACTION_TARGETS}")
        self.root, self.split, self.transform, self.images = Path(root), split, transform, images
        self.action_target = action_target
        self.manifest = Manifest.load(self.root)
        self.config = self.manifest.config
        entries = [e for e in self.manifest.built()
                   if split == "all" or split_of(e["id"], self.manifest.val_fraction) == split]
        self.episodes = [StoredEpisode(episode_dir(self.root, e["id"])) for e in entries]
        counts = [e.timeline.accepted.size for e in self.episodes]
        self._starts = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[StoredEpisode, int]:
        """(episode, tick index) of sample ``index``."""
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} of {len(self)}")
        which = int(np.searchsorted(self._starts, index, side="right") - 1)
        episode = self.episodes[which]
        return episode, int(episode.timeline.accepted[index - self._starts[which]])

    def sample(self, index: int) -> Sample:
        """Sample ``index`` as numpy arrays (physical units) and labels, before ``transform``."""
        episode, tick = self.locate(index)
        timeline, info = episode.timeline, episode.info
        sample = sample_window(timeline, tick, self.config.horizon, self.action_target)
        if timeline.scene is not None:
            sample["scene"] = timeline.scene[tick].astype(np.float64)
        if self.images:
            sample["images"] = {v: episode.image_at(v, tick) for v in self.config.views}
        goal = int(timeline.subgoal_index[tick])
        chain = info["subgoals"]
        phase = int(timeline.phase_id[tick])
        sample.update(
            instruction=info["instruction"], next_instruction=next_instruction(chain, goal), subgoal_index=goal,
            verb=chain[goal][0] if 0 <= goal < len(chain) else "",
            subgoal_instruction=chain[goal][1] if 0 <= goal < len(chain) else "",
            phase=timeline.phases[phase] if phase >= 0 else "",
            contact=bool(timeline.contact[tick]), task=info["task"], episode=info["id"], seed=int(info["seed"]),
            success=bool(info["success"]), time_s=float(timeline.tick_time(tick)))
        return sample

    def __getitem__(self, index: int) -> Sample:
        sample = self.sample(index)
        return to_tensors(self.transform(sample) if self.transform else sample)


def to_tensors(sample: Sample) -> Sample:
    """Arrays -> tensors (floats as float32, images as uint8, masks as bool); labels unchanged."""
    out: Sample = {}
    for key, value in sample.items():
        if isinstance(value, dict):
            out[key] = to_tensors(value)
        elif isinstance(value, np.ndarray):
            array = value.astype(np.float32) if value.dtype.kind == "f" else value
            out[key] = torch.from_numpy(np.ascontiguousarray(array))
        else:
            out[key] = value
    return out


def make_loader(dataset: Dataset, batch_size: int = 64, workers: int = 1, shuffle: bool = True,
                seed: int = 0) -> DataLoader:
    """A DataLoader over ``dataset`` (persistent workers, seeded shuffling).

    Args:
        dataset: e.g. a :class:`SampleDataset`.
        batch_size: samples per batch.
        workers: loader processes (0: in the calling process).
        shuffle: reshuffle every epoch.
        seed: the shuffling generator's seed.
    """
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=workers,
                      persistent_workers=workers > 0, generator=generator, drop_last=False,
                      prefetch_factor=4 if workers > 0 else None)
