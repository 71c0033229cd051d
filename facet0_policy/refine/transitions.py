"""A rollout dataset as the critic's transitions: each decision tick's representation h^c, the proposal the rollout's
coarse policy made for it (as the bag recorded it on ``/policy/coarse_chunk``), the policy's own proposals there,
and the labels of the tick (``label_episode``).

The critic ranks proposals (the paper's Q(h, Y), Y the chunk and the wrench it is expected to cause), so it trains
on the proposal itself, not on the dataset's target: that holds the measured wrench over the next 50 ticks and the
targets applied over them, later decisions and the supervisor's takeovers among them, while a transition spans a
few ticks. A decision before the bag's first chunk takes the policy's own proposal (``proposal_recorded`` False).

Decisions are every ``stride``-th accepted tick of an episode's timeline; a transition runs from one decision to the
next and earns the step rewards of the ticks between them. Encoding runs the frozen coarse model once per decision
(:meth:`CoarsePolicyModel.context`), then ``proposals`` flows from that one encoding.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import Callable, Iterable, Self

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from facet0_policy.checkpoint import Checkpoint
from facet0_policy.data.bag import Stream, read_chunks, read_episode
from facet0_policy.data.loader import SampleDataset
from facet0_policy.data.store import Manifest
from facet0_policy.data.transforms import relative_chunk
from facet0_policy.interface import advance_chunk, elapsed_rows
from facet0_policy.model.coarse import CoarsePolicyModel
from facet0_policy.model.config import ACTION_WIDTH, CoarseModelConfig
from facet0_policy.model.flow import euler_integrate
from facet0_policy.model.vocab import Tokenizer
from facet0_policy.refine.credit import CreditConfig
from facet0_policy.refine.labels import EpisodeLabels, label_episode
from facet0_policy.refine.reward import RewardConfig
from facet0_policy.train.data import ModelSamples

_LENGTHS = ("instruction_length", "max_subgoals", "answer_length")


class NpzRecord:
    """A dataclass of arrays saved as one .npz, written to a temporary name and renamed (a crash leaves no
    half-written cache)."""

    def save(self, path: Path) -> None:
        path = Path(path)
        temporary = path.with_name(f".tmp-{path.name}")
        with open(temporary, "wb") as stream:
            np.savez(stream, **{f.name: getattr(self, f.name) for f in fields(self)})
        temporary.replace(path)

    @classmethod
    def load(cls, path: Path) -> Self:
        with np.load(path) as arrays:
            return cls(**{f.name: arrays[f.name] for f in fields(cls)})


@dataclass(eq=False)
class Transitions(NpzRecord):
    """One row per decision tick of a rollout dataset (N rows over E episodes).

    ``next_row`` is the row of the episode's next decision (-1 for the last); ``done`` marks the last decision of a
    terminal episode (its chain complete); the last decision of a truncated one (a timeout) has no target and
    trains no TD term.
    """

    episode: np.ndarray  # (N,) index into episode_ids
    tick: np.ndarray  # (N,) the tick on the episode's timeline
    representation: np.ndarray  # (N, D) h^c
    proposed: np.ndarray  # (N, H, 16) the proposal the rollout's policy made (recorded), normalised relative
    proposal_recorded: np.ndarray  # (N,) bool, ``proposed`` is the bag's (False: the policy's own, re-generated)
    proposals: np.ndarray  # (N, K, H, 16) the policy's own proposals at the tick
    next_wrench: np.ndarray  # (N, 6) the wrench measured one row after the decision, normalised (0 where not valid)
    next_wrench_valid: np.ndarray  # (N,) bool
    reward: np.ndarray  # (N,) the rewards of the ticks up to the next decision
    intensity: np.ndarray  # (N,) c_t
    in_contact: np.ndarray  # (N,) bool, the regime
    intervened: np.ndarray  # (N,) bool, the supervisor drove the tick
    progress: np.ndarray  # (N,) share of the chain complete
    subgoal_reached: np.ndarray  # (N,) bool, the sub-goal in force is completed later
    next_row: np.ndarray  # (N,) int
    done: np.ndarray  # (N,) bool
    episode_ids: np.ndarray  # (E,) str

    def __len__(self) -> int:
        return len(self.tick)

    def rows_of(self, episode: int) -> np.ndarray:
        return np.flatnonzero(self.episode == episode)


def decision_rows(labels: EpisodeLabels, accepted: np.ndarray, stride: int) -> dict[str, np.ndarray]:
    """The per-decision labels of one episode: decisions at every ``stride``-th accepted tick, each earning the
    rewards of the ticks from it to the next decision (the last: to the episode's end)."""
    ticks = np.asarray(accepted[::stride], np.int64)
    ends = np.append(ticks[1:], len(labels.rewards))
    cumulative = np.concatenate([[0.0], np.cumsum(labels.rewards)])
    count = len(ticks)
    done = np.zeros(count, bool)
    if count:
        done[-1] = labels.terminal
    return {"tick": ticks, "reward": cumulative[ends] - cumulative[ticks], "intensity": labels.intensity[ticks],
            "in_contact": labels.in_contact[ticks], "intervened": labels.intervened[ticks],
            "progress": labels.progress[ticks], "subgoal_reached": labels.subgoal_reached[ticks], "done": done}


def coarse_model(checkpoint: Checkpoint) -> CoarsePolicyModel:
    """The checkpoint's coarse model, frozen, in eval mode."""
    model = CoarsePolicyModel(CoarseModelConfig.from_dict(checkpoint.model_config))
    model.load_state_dict(checkpoint.state_dict)
    model.eval().requires_grad_(False)
    return model


@torch.no_grad()
def encode(model: CoarsePolicyModel, batch: dict[str, torch.Tensor], proposals: int, noise_scale: float,
           generator: torch.Generator, read_wrench: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """(h^c (B, D), the policy's proposals (B, K, H, 16)) of a batch of model inputs, from one encoding each;
    ``read_wrench=False``: h from a context without the wrench-history token (the proposals from the policy's own)."""
    context = model.context(batch)
    b, width = batch["state"].shape[0], model.chunk_width
    many = context.repeat(proposals)
    noise = noise_scale * torch.randn(b * proposals, model.config.horizon, width, generator=generator)
    flow = euler_integrate(lambda x, tau: model.velocity(x, tau, many), noise, model.config.flow_steps)
    if width < 16:
        flow = torch.cat([flow, torch.zeros(*flow.shape[:2], 16 - width)], -1)
    h = model.representation(context if read_wrench else model.context(batch, wrench=False))
    return h, flow.view(b, proposals, *flow.shape[1:])


def _model_samples(dataset: Path, checkpoint: Checkpoint, config: CoarseModelConfig) -> ModelSamples:
    """Every sample of ``dataset`` (all splits) as ``checkpoint``'s coarse model reads it."""
    return ModelSamples(dataset, "all", config, checkpoint.normalizer, Tokenizer(config.vocabulary),
                        {k: getattr(config, k) for k in _LENGTHS})


@torch.no_grad()
def representations(dataset: Path, checkpoint: Checkpoint, max_samples: int = 2048, batch_size: int = 32,
                    seed: int = 0) -> np.ndarray:
    """(N, D) h^c of up to ``max_samples`` samples of ``dataset`` (all splits, drawn by ``seed``) under the coarse
    model of ``checkpoint``: what a bottleneck fitted on that model reads."""
    model = coarse_model(checkpoint)
    samples = _model_samples(dataset, checkpoint, model.config)
    picks = np.random.default_rng(seed).choice(len(samples), min(max_samples, len(samples)), replace=False)
    loader = DataLoader(Subset(samples, np.sort(picks).tolist()), batch_size)
    return np.concatenate([model.representation(model.context(batch)).numpy() for batch in loader])


def build_transitions(dataset: Path, checkpoint: Checkpoint, reward: RewardConfig, credit: CreditConfig,
                      stride: int = 1, proposals: int = 1, batch_size: int = 32, seed: int = 0,
                      progress: Callable[[Iterable], Iterable] | None = None, read_wrench: bool = True
                      ) -> Transitions:
    """The transitions of every built episode of ``dataset`` (all splits) under the coarse policy of ``checkpoint``.

    Args:
        dataset: a dataset built from rollout bags (``include_failed``: most rollouts fail).
        checkpoint: the coarse policy whose representation the critic reads and whose proposals V averages.
        reward, credit: the step reward and the contact intensity's configs.
        stride: accepted ticks between decisions (>= 1).
        proposals: K, the policy's proposals per decision, drawn from ``noise_scale`` 1 noise (K = 1: from
            the checkpoint's own inference noise, the proposal the cell would execute).
        batch_size: decisions per forward pass.
        seed: of the proposals' noise.
        progress: wraps the iteration over batches (e.g. tqdm).
        read_wrench: False: h reads no wrench (the vision-and-state critic's; ``CoarsePolicyModel.context``).
    """
    if stride < 1 or proposals < 1:
        raise ValueError(f"build_transitions: stride = {stride}, proposals = {proposals}, allowed >= 1 each")
    model = coarse_model(checkpoint)
    config = model.config
    samples = _model_samples(dataset, checkpoint, config)

    def normalised(raw: dict, chunk: np.ndarray) -> np.ndarray:
        relative = relative_chunk(raw["state"], chunk, config.chunk_rotation)
        return checkpoint.normalizer.normalize("relative_chunk", relative, raw.get("verb")).astype(np.float32)

    columns, flat, recorded = _label_columns(samples.samples, reward, credit, stride, normalised)
    loader = DataLoader(Subset(samples, flat.tolist()), batch_size)
    generator = torch.Generator().manual_seed(seed)
    noise_scale = 1.0 if proposals > 1 else config.inference_noise
    parts: dict[str, list[np.ndarray]] = {"representation": [], "proposals": [], "next_wrench": [],
                                          "next_wrench_valid": []}
    for batch in progress(loader) if progress else loader:
        h, own = encode(model, batch, proposals, noise_scale, generator, read_wrench)
        valid = batch["wrench_mask"][:, 0]
        for key, value in (("representation", h), ("proposals", own),
                           ("next_wrench", batch["target"][:, 0, ACTION_WIDTH:] * valid[:, None]),
                           ("next_wrench_valid", valid)):
            parts[key].append(value.numpy())
    encoded = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    proposed = np.where(recorded["proposal_recorded"][:, None, None], recorded["proposed"],
                        encoded["proposals"][:, 0] if len(flat) else recorded["proposed"])
    return Transitions(**columns, **encoded, proposed=proposed.astype(np.float32),
                       proposal_recorded=recorded["proposal_recorded"])


def _label_columns(samples: SampleDataset, reward: RewardConfig, credit: CreditConfig, stride: int,
                   normalised: Callable[[dict, np.ndarray], np.ndarray]
                   ) -> tuple[dict[str, np.ndarray], np.ndarray, dict[str, np.ndarray]]:
    """The label columns of every decision, the decisions' flat sample indices in ``samples``, and the proposal each
    decision's bag recorded (``normalised``: a raw sample and an absolute (H, 13) chunk -> the model's (H, 16))."""
    rows: dict[str, list[np.ndarray]] = {}
    flat, start, offset = [], 0, 0
    proposed, recorded = [], []
    paths = {e["id"]: e["path"] for e in Manifest.load(samples.root).built()}
    for index, stored in enumerate(samples.episodes):
        bag = Path(paths[stored.id])
        labels = label_episode(read_episode(bag, ()), stored.timeline, reward, credit)
        accepted = stored.timeline.accepted
        decisions = decision_rows(labels, accepted, stride)
        count = len(decisions["tick"])
        decisions["episode"] = np.full(count, index)
        decisions["next_row"] = np.where(np.arange(count) < count - 1, offset + np.arange(count) + 1, -1)
        for key, value in decisions.items():
            rows.setdefault(key, []).append(value)
        indices = start + np.arange(0, len(accepted), stride)
        chunks = read_chunks(bag)
        for sample_index, tick in zip(indices, decisions["tick"]):
            chunk = recorded_proposal(chunks, float(stored.timeline.tick_time(int(tick))))
            recorded.append(chunk is not None)
            proposed.append(normalised(samples.sample(int(sample_index)), chunk) if chunk is not None else None)
        flat.append(indices)
        start, offset = start + len(accepted), offset + count
    columns = {k: np.concatenate(v) for k, v in rows.items()}
    columns["episode_ids"] = np.array([e.id for e in samples.episodes])
    shape = next((p.shape for p in proposed if p is not None), (samples.config.horizon, 16))
    stacked = np.stack([p if p is not None else np.zeros(shape, np.float32) for p in proposed]) if proposed else (
        np.zeros((0, *shape), np.float32))
    return (columns, np.concatenate(flat) if flat else np.zeros(0, np.int64),
            {"proposed": stacked, "proposal_recorded": np.array(recorded, bool)})


def recorded_proposal(chunks: Stream, time_s: float) -> np.ndarray | None:
    """(H, 13) the latest chunk of ``chunks`` decided for an observation at or before ``time_s``, its rows elapsed by
    then dropped (the last repeated); None before the first."""
    index = int(np.searchsorted(chunks.stamps_s, time_s + 1e-6, side="right")) - 1
    if index < 0:
        return None
    chunk = chunks.values[index]
    return advance_chunk(chunk, min(elapsed_rows(float(chunks.stamps_s[index]), time_s), len(chunk) - 1))
