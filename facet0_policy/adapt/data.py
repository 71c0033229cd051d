"""The local actor's data: every accepted tick of a dataset as (e_t, a_t, r_t, d_t, e_{t+1}, w_{t+1}), and the task's
action box.

e_t is what the actor reads: the representation h^c (its FACET token is taken later, by the bottleneck), the
kinematic state [x, g] and the measured wrench w_t normalised as the coarse model's inputs, and the frozen policy's
reference a~_t (the first row of its proposal at the tick). a_t is the applied (safety-filtered) target of the tick,
w_{t+1} the wrench measured at the next tick. A tick is a behaviour-cloning sample where a demonstration or a
successful intervention drove it.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from facet0_policy.checkpoint import Checkpoint
from facet0_policy.data.bag import read_episode
from facet0_policy.data.store import Manifest
from facet0_policy.data.transforms import denormalize_chunk
from facet0_policy.model.vocab import Tokenizer
from facet0_policy.refine.credit import CreditConfig
from facet0_policy.refine.labels import label_episode
from facet0_policy.refine.reward import RewardConfig
from facet0_policy.refine.transitions import NpzRecord, coarse_model, encode
from facet0_policy.train.data import ModelSamples

# the task action space M_T: position and gripper; the rotation follows the frozen reference (the tool's rotation
# vector wraps at pi, where a box on its components would cut the tool-down pose in two)
TASK_MASK = np.array([1, 1, 1, 0, 0, 0, 1], np.float32)
POSITION_MARGIN_M = 0.01  # the box: the demonstrations' applied targets, widened by this on x, y and z


@dataclass(eq=False)
class AdaptationData(NpzRecord):
    """One row per accepted tick (N rows)."""

    representation: np.ndarray  # (N, D) h^c
    state: np.ndarray  # (N, 7) [x, g] normalised
    wrench: np.ndarray  # (N, 6) w_t normalised
    reference: np.ndarray  # (N, 7) a~_t, absolute
    applied: np.ndarray  # (N, 7) a_t, absolute
    next_wrench: np.ndarray  # (N, 6) w_{t+1} normalised
    reward: np.ndarray  # (N,)
    done: np.ndarray  # (N,) bool
    next_row: np.ndarray  # (N,) the episode's next tick's row (-1: the last)
    behaviour_cloning: np.ndarray  # (N,) bool: a demonstration's or a successful intervention's tick

    def __len__(self) -> int:
        return len(self.reward)

    @classmethod
    def concatenate(cls, parts: list[AdaptationData]) -> AdaptationData:
        offsets = np.cumsum([0] + [len(p) for p in parts[:-1]])
        columns = {f.name: np.concatenate([getattr(p, f.name) for p in parts]) for f in fields(cls)
                   if f.name != "next_row"}
        rows = [np.where(p.next_row >= 0, p.next_row + o, -1) for p, o in zip(parts, offsets)]
        return cls(**columns, next_row=np.concatenate(rows))


def completed_interventions(bag: Path) -> list[tuple[float, float]]:
    """[start_s, end_s) of the bag's interventions whose sub-goal was completed (its ``episode.json``, written after
    the fact: the success filter; none without one)."""
    record = bag / "episode.json"
    if not record.is_file():
        return []
    entries = json.loads(record.read_text(encoding="utf-8")).get("interventions", [])
    return [(float(e["start_s"]), float(e["end_s"])) for e in entries if e.get("completed")]


def action_box(applied: np.ndarray, margin_m: float = POSITION_MARGIN_M) -> tuple[np.ndarray, np.ndarray]:
    """[a_min, a_max] (7,) each: the applied targets' range, the position widened by ``margin_m``, the rotation the
    whole circle (it follows the reference), the gripper [0, 1]."""
    low, high = applied.min(0).astype(np.float64), applied.max(0).astype(np.float64)
    low[:3] -= margin_m
    high[:3] += margin_m
    low[3:6], high[3:6] = -np.pi, np.pi
    low[6], high[6] = 0.0, 1.0
    return low, high


def build_adaptation_data(dataset: Path, checkpoint: Checkpoint, reward: RewardConfig, credit: CreditConfig,
                          demonstrations: bool, batch_size: int = 32) -> AdaptationData:
    """Every accepted tick of ``dataset`` under the frozen coarse policy of ``checkpoint``; with
    ``demonstrations`` every tick is a behaviour-cloning sample, else those of completed interventions."""
    model = coarse_model(checkpoint)
    config, normalizer = model.config, checkpoint.normalizer
    samples = ModelSamples(dataset, "all", config, normalizer, Tokenizer(config.vocabulary),
                           {k: getattr(config, k) for k in ("instruction_length", "max_subgoals", "answer_length")})
    paths = {e["id"]: e["path"] for e in Manifest.load(dataset).built()}
    columns: dict[str, list[np.ndarray]] = {f.name: [] for f in fields(AdaptationData)}
    generator, start = torch.Generator().manual_seed(0), 0
    for stored in samples.samples.episodes:
        episode = read_episode(Path(paths[stored.id]), ())
        labels = label_episode(episode, stored.timeline, reward, credit)
        accepted = stored.timeline.accepted
        count = len(accepted)
        loader = DataLoader(torch.utils.data.Subset(samples, list(range(start, start + count))), batch_size)
        encoded = [encode(model, batch, 1, config.inference_noise, generator) for batch in loader]
        physical = [samples.samples.sample(i) for i in range(start, start + count)]
        columns["representation"].append(torch.cat([h for h, _ in encoded]).numpy())
        proposals = torch.cat([p[:, 0] for _, p in encoded]).numpy()
        columns["reference"].append(np.stack([
            denormalize_chunk(normalizer, s["state"], y, s["verb"], config.chunk_rotation)[0, :7]
            for s, y in zip(physical, proposals)]))
        columns["state"].append(np.stack([normalizer.normalize("kinematic_state", s["state"]) for s in physical]))
        columns["wrench"].append(np.stack([normalizer.normalize("wrench_history", s["wrench_history"][-1])
                                           for s in physical]))
        columns["applied"].append(np.stack([s["target"][0, :7] for s in physical]))
        columns["next_wrench"].append(np.stack([normalizer.normalize("wrench_history", s["target"][0, 7:])
                                                for s in physical]))
        columns["reward"].append(labels.rewards[accepted])
        done = np.zeros(count, bool)
        done[-1:] = labels.terminal
        columns["done"].append(done)
        columns["next_row"].append(np.where(np.arange(count) < count - 1, sum(map(len, columns["reward"][:-1]))
                                            + np.arange(count) + 1, -1))
        completed = np.zeros(stored.timeline.ticks, bool)
        ticks_s = stored.timeline.tick_time(np.arange(stored.timeline.ticks))
        for segment in completed_interventions(Path(paths[stored.id])):
            completed |= (segment[0] <= ticks_s) & (ticks_s < segment[1])
        columns["behaviour_cloning"].append(np.ones(count, bool) if demonstrations else completed[accepted])
        start += count
    return AdaptationData(**{k: np.concatenate(v).astype(np.float32) if k not in ("done", "next_row",
                                                                                   "behaviour_cloning")
                             else np.concatenate(v) for k, v in columns.items()})
