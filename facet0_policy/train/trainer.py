"""The training loop: seeded, resumable from its last checkpoint, data-parallel under ``torchrun``.

An output folder holds ``checkpoint/`` (the latest model: what a backend loads and what ships),
``resume/`` (the optimisers' state and the step, written with every checkpoint), ``train_log.csv``
(one row per validation pass) and ``curves.png``. Running the same command again resumes from
``resume/``; the sample order after a resume is drawn afresh from the seed and the step.

The coarse model alternates its two branches with separate AdamW optimisers (the semantic one on
every ``semantic_every``-th update, 4 : 1 by default): the losses are never summed.
"""
from __future__ import annotations

import csv
import json
import logging
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import Tensor, nn
from torch.utils.data import DataLoader, WeightedRandomSampler

from facet0_policy.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.store import Manifest
from facet0_policy.data.transforms import fit_normalizer, offsets_centred
from facet0_policy.interface import Normalizer
from facet0_policy.model.coarse import CoarsePolicyModel
from facet0_policy.model.config import CoarseModelConfig, RefinementModelConfig
from facet0_policy.model.inputs import REQUIRED_STATS, VERB_IDS
from facet0_policy.model.refinement import RefinementModel
from facet0_policy.model.vocab import Tokenizer, guided_vocabulary, task_vocabulary
from facet0_policy.train.config import TrainConfig
from facet0_policy.train.data import (
    ModelSamples,
    SampleLabels,
    StateNoise,
    mixture_weights,
    sample_tiers,
    verb_samples,
)

_LOG = logging.getLogger("facet0.train")
LOG_FILE = "train_log.csv"
CURVES_FILE = "curves.png"
CHECKPOINT_DIR = "checkpoint"
RESUME_DIR = "resume"
ALIGN_TASKS = ("ram", "cpu", "disk", "gpu")  # the tasks with an align sub-goal (facet0_sim.tasks)
LOG_FIELDS = ("step", "wall_s", "steps_per_s", "lr", "train_action", "train_wrench", "train_semantic",
              "val_action", "val_wrench", "val_semantic", "val_answer_accuracy", "val_position_mm",
              *(f"val_align_lateral_mm_{task}" for task in ALIGN_TASKS))
_LENGTH_FIELDS = ("instruction_length", "max_subgoals", "answer_length")
# the coarse model's tensors with one row per vocabulary word (grown when a fine-tune adds a word: the tag)
VOCABULARY_ROWS = ("word_embedding.weight", "answer_out.weight", "answer_out.bias")


@dataclass(frozen=True)
class Distributed:
    """This process's place in a ``torchrun`` job (rank 0 of 1 without one)."""

    rank: int = 0
    world: int = 1

    @property
    def main(self) -> bool:
        return self.rank == 0

    @staticmethod
    def from_env(device: torch.device) -> Distributed:
        world = int(os.environ.get("WORLD_SIZE", "1"))
        if world == 1:
            return Distributed()
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        return Distributed(torch.distributed.get_rank(), world)

    def close(self) -> None:
        """Tear the process group down before the process exits: gloo's threads left to the interpreter's exit
        aborted a rank ("terminate called without an active exception", exit -6) in one CI run."""
        if self.world > 1 and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()


def model_config(config: TrainConfig, dataset: SampleConfig, guided: bool = False
                 ) -> CoarseModelConfig | RefinementModelConfig:
    """The model configuration: the train config's ``model`` fields with the dataset's layout and the vocabulary
    (with the positive tag when ``guided``: value refinement)."""
    vocabulary = guided_vocabulary(task_vocabulary()) if guided else task_vocabulary()
    fields = {"vocabulary": vocabulary, "horizon": dataset.horizon, "history_length": dataset.history_length,
              **config.model}
    if config.kind == "coarse":
        fields.setdefault("views", dataset.views)
        return CoarseModelConfig.from_dict(fields)
    return RefinementModelConfig.from_dict(fields)


def build_model(config: CoarseModelConfig | RefinementModelConfig) -> nn.Module:
    return CoarsePolicyModel(config) if isinstance(config, CoarseModelConfig) else RefinementModel(config)


class Objective(nn.Module):
    """The model with the loss of one branch as its forward (what DistributedDataParallel wraps)."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model

    def forward(self, batch: dict[str, Tensor], branch: str) -> tuple[Tensor, dict[str, float]]:
        if branch == "semantic":
            return self.model.semantic_loss(batch)
        if isinstance(self.model, CoarsePolicyModel):
            return self.model.action_wrench_loss(batch)
        return self.model.loss(batch)


def branches(config: TrainConfig) -> Callable[[int], str]:
    """Update k -> its branch: the semantic one on k % semantic_every == semantic_every - 1 (coarse only)."""
    every = config.semantic_every if config.kind == "coarse" else 0
    return lambda k: "semantic" if every and k % every == every - 1 else "action"


def learning_rate(config: TrainConfig, peak: float, step: int) -> float:
    """Linear warm-up to ``peak``, then cosine decay to 10 % of it at ``config.steps``."""
    if step < config.warmup_steps:
        return peak * (step + 1) / config.warmup_steps
    progress = min(1.0, (step - config.warmup_steps) / max(1, config.steps - config.warmup_steps))
    return peak * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * progress)))


def optimizers(model: nn.Module, config: TrainConfig) -> dict[str, torch.optim.Optimizer]:
    """Branch -> AdamW: "action" (the action–wrench branch, or the refinement model) and "semantic" (coarse)."""
    if isinstance(model, CoarsePolicyModel):
        return {"action": torch.optim.AdamW(model.action_parameters(), config.lr, weight_decay=config.weight_decay),
                "semantic": torch.optim.AdamW(model.semantic_parameters(), config.semantic_lr,
                                              weight_decay=config.weight_decay)}
    return {"action": torch.optim.AdamW(model.parameters(), config.lr, weight_decay=config.weight_decay)}


# ----- resume state: the optimisers in safetensors, never pickled -----
def save_optimizers(folder: Path, optimizers_: dict[str, torch.optim.Optimizer], step: int) -> None:
    """Write ``folder`` atomically: one safetensors file of every optimiser's tensors and a JSON of the rest."""
    temporary = folder.with_name(f".tmp-{folder.name}")
    shutil.rmtree(temporary, ignore_errors=True)
    temporary.mkdir(parents=True)
    tensors: dict[str, Tensor] = {}
    meta: dict[str, Any] = {"step": step, "optimizers": {}}
    for name, optimizer in optimizers_.items():
        state = optimizer.state_dict()
        scalars = {}
        for pid, entries in state["state"].items():
            for key, value in entries.items():
                if torch.is_tensor(value):
                    tensors[f"{name}.{pid}.{key}"] = value.detach().cpu().contiguous()
                else:
                    scalars[f"{pid}.{key}"] = value
        meta["optimizers"][name] = {"param_groups": state["param_groups"], "scalars": scalars}
    save_file(tensors, str(temporary / "optimizers.safetensors"))
    (temporary / "resume.json").write_text(json.dumps(meta, indent=1), encoding="utf-8")
    old = folder.with_name(f".old-{folder.name}")
    shutil.rmtree(old, ignore_errors=True)
    if folder.exists():
        os.replace(folder, old)
    os.replace(temporary, folder)
    shutil.rmtree(old, ignore_errors=True)


def load_optimizers(folder: Path, optimizers_: dict[str, torch.optim.Optimizer]) -> int:
    """Restore the optimisers from ``folder``; the step it was written at."""
    meta = json.loads((folder / "resume.json").read_text(encoding="utf-8"))
    tensors = load_file(str(folder / "optimizers.safetensors"))
    for name, optimizer in optimizers_.items():
        saved = meta["optimizers"][name]
        state: dict[int, dict[str, Any]] = {}
        for key, value in saved["scalars"].items():
            pid, entry = key.split(".", 1)
            state.setdefault(int(pid), {})[entry] = value
        prefix = f"{name}."
        for key, value in tensors.items():
            if key.startswith(prefix):
                pid, entry = key[len(prefix):].split(".", 1)
                state.setdefault(int(pid), {})[entry] = value
        optimizer.load_state_dict({"state": state, "param_groups": saved["param_groups"]})
    return int(meta["step"])


# ----- the loop -----
ALIGN_PROBE_SAMPLES = 32  # validation align samples per task whose generated rows' lateral error is reported


def _layout(per_row: bool, per_verb: bool) -> str:
    return ("per row" if per_row else "pooled") + (" and per verb" if per_verb else "")


def _origin(centred: bool) -> str:
    return "mean" if centred else "zero"


class Trainer:
    """One training run into ``output`` (see the module docstring).

    Args:
        config: the training configuration.
        dataset: the built dataset directory.
        output: the run folder.
        device: "cpu", "cuda" or "cuda:N".
        init: a checkpoint folder whose weights and statistics start the run (fine-tuning), or None.
        progress: draw a progress bar (rank 0).
        labels: value refinement's per-sample weights and positive labels (coarse only; the vocabulary then
            gains the positive tag), or None for plain imitation.
    """

    def __init__(self, config: TrainConfig, dataset: Path, output: Path, device: str = "cpu",
                 init: Path | None = None, progress: bool = True, labels: SampleLabels | None = None) -> None:
        self.config, self.dataset, self.output = config, Path(dataset), Path(output)
        self.device = torch.device(device)
        self.progress = progress
        torch.set_num_threads(config.threads or os.cpu_count() or 1)
        self.dist = Distributed.from_env(self.device)
        manifest = Manifest.load(self.dataset)
        if labels is not None and config.kind != "coarse":
            raise ValueError(f"value-refinement labels train the coarse model, not a {config.kind} one")
        self.model_config = model_config(config, manifest.config, guided=labels is not None)
        self.tokenizer = Tokenizer(self.model_config.vocabulary)
        resume = self.output / CHECKPOINT_DIR
        start = resume if (resume / "checkpoint.json").exists() else init
        torch.manual_seed(config.seed)
        self.model = build_model(self.model_config).to(self.device)
        self.normalizer = self._load_start(start, fine_tune=start != resume) if start else self._fit_normalizer()
        self.optimizers = optimizers(self.model, config)
        self.step = 0
        if start == resume and (self.output / RESUME_DIR / "resume.json").exists():
            self.step = load_optimizers(self.output / RESUME_DIR, self.optimizers)
        lengths = {k: getattr(self.model_config, k) for k in _LENGTH_FIELDS if hasattr(self.model_config, k)}
        noise = StateNoise(config.state_noise_m, config.state_noise_probability) if config.state_noise_m else None
        self.train_set, self.val_set = (ModelSamples(self.dataset, split, self.model_config, self.normalizer,
                                                     self.tokenizer, lengths, config.action_target,
                                                     noise if split == "train" else None, labels,
                                                     config.tag_probability, config.target_clip)
                                        for split in ("train", "val"))
        if len(self.train_set) == 0:
            raise ValueError(f"{self.dataset}: the train split has no samples")
        self.weights = mixture_weights(sample_tiers(self.train_set.samples), config.mixture)
        self.align_probe = (verb_samples(self.val_set.samples, "align", ALIGN_PROBE_SAMPLES, config.seed)
                            if config.kind == "coarse" else {})
        self.objective: nn.Module = Objective(self.model)
        if self.dist.world > 1:
            self.objective = nn.parallel.DistributedDataParallel(self.objective, find_unused_parameters=True)
        self.branch = branches(config)

    def _fit_normalizer(self) -> Normalizer:
        return fit_normalizer(self.dataset, "train", self.config.normalizer_samples, self.config.seed,
                              per_row=self.config.per_row_stats, action_target=self.config.action_target,
                              centre_offsets=self.config.centre_offsets, per_verb=self.config.per_verb_stats,
                              rotation=self.model_config.chunk_rotation)

    def _load_start(self, folder: Path, fine_tune: bool) -> Normalizer:
        """The weights of ``folder`` loaded; its statistics, or freshly fitted ones when fine-tuning from stats of
        another layout (``per_row_stats``), pose (``action_target``) or offset origin (``centre_offsets``) than
        the config asks for."""
        checkpoint = load_checkpoint(folder, kind=self.config.kind, required_stats=REQUIRED_STATS,
                                     expect={k: list(v) if isinstance(v, tuple) else v
                                             for k, v in self.model_config.to_dict().items()
                                             if k in ("columns", "horizon", "history_length", "views")})
        saved_rotation = checkpoint.model_config.get("chunk_rotation", "absolute")  # older checkpoints: absolute
        if saved_rotation != self.model_config.chunk_rotation:
            raise ValueError(f"{folder}: its chunk rows hold the rotation {saved_rotation}, the config asks for "
                             f"{self.model_config.chunk_rotation} (model.chunk_rotation)")
        self.model.load_state_dict(self._grown(checkpoint.state_dict,
                                               tuple(checkpoint.model_config.get("vocabulary", ())), folder))
        chunk = checkpoint.normalizer.stats["relative_chunk"]
        trained = (_layout(chunk.mean.ndim == 2, bool(checkpoint.normalizer.groups("relative_chunk"))),
                   checkpoint.train_config.get("action_target", "commanded"), _origin(offsets_centred(chunk)))
        wanted = (_layout(self.config.per_row_stats, self.config.per_verb_stats), self.config.action_target,
                  _origin(self.config.centre_offsets))
        if fine_tune and trained != wanted:
            _LOG.info("%s: its chunk stats are %s of the %s pose with the offsets about their %s, the config asks "
                      "for %s of the %s pose about their %s: fitting them again", folder, *trained, *wanted)
            return self._fit_normalizer()
        return checkpoint.normalizer

    def _grown(self, state: dict[str, Tensor], vocabulary: tuple[str, ...], folder: Path) -> dict[str, Tensor]:
        """``state`` with its per-word rows moved to this model's vocabulary, a word it lacks (the tag) keeping
        its fresh initialisation; CheckpointError where the checkpoint has a word this vocabulary lacks."""
        wanted = self.model_config.vocabulary
        if vocabulary == wanted:
            return state
        lost = [w for w in vocabulary if w not in wanted]
        if lost or not vocabulary:
            raise CheckpointError(f"{folder}: model_config.vocabulary has {len(vocabulary)} words, {lost or 'none'} "
                                  f"of them not in this run's vocabulary of {len(wanted)}: the model would lose them")
        rows = torch.tensor([wanted.index(w) for w in vocabulary])
        fresh, state = self.model.state_dict(), dict(state)
        for key in VOCABULARY_ROWS:
            if key in state:
                grown = fresh[key].clone()
                grown[rows] = state[key]
                state[key] = grown
        _LOG.info("%s: vocabulary of %d words grown to %d (%s)", folder, len(vocabulary), len(wanted),
                  ", ".join(w for w in wanted if w not in vocabulary))
        return state

    def batches(self) -> Iterator[dict[str, Tensor]]:
        """Training batches drawn under the mixture pyramid, seeded by the seed, the rank and the step."""
        generator = torch.Generator().manual_seed(self.config.seed * 1_000_003 + self.dist.rank * 7919 + self.step)
        remaining = (self.config.steps - self.step) * self.config.batch_size
        sampler = WeightedRandomSampler(torch.as_tensor(self.weights), max(remaining, 1), replacement=True,
                                        generator=generator)
        loader = DataLoader(self.train_set, self.config.batch_size, sampler=sampler, num_workers=self.config.workers,
                            prefetch_factor=4 if self.config.workers else None, drop_last=True,
                            persistent_workers=False)
        for batch in loader:
            yield {k: v.to(self.device) for k, v in batch.items()}

    def update(self, batch: dict[str, Tensor]) -> dict[str, float]:
        branch = self.branch(self.step)
        optimizer = self.optimizers[branch]
        peak = self.config.semantic_lr if branch == "semantic" else self.config.lr
        for group in optimizer.param_groups:
            group["lr"] = learning_rate(self.config, peak, self.step)
        self.model.train()
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.config.bf16):
            loss, parts = self.objective(batch, branch)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_([p for g in optimizer.param_groups for p in g["params"]],
                                       self.config.grad_clip)
        optimizer.step()
        self.step += 1
        return parts

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Validation losses on a fixed subset of the val split (fixed noise), and one batch's sampled chunk error."""
        if len(self.val_set) == 0:
            return {}
        self.model.eval()
        count = min(len(self.val_set), self.config.val_batches * self.config.batch_size)
        picks = np.random.default_rng(self.config.seed).permutation(len(self.val_set))[:count]
        loader = DataLoader(torch.utils.data.Subset(self.val_set, picks.tolist()), self.config.batch_size)
        torch.manual_seed(self.config.seed + 1)  # the same noise and tau at every pass: comparable losses
        totals: dict[str, list[float]] = {}
        first: dict[str, Tensor] | None = None
        for batch in loader:
            batch = {k: v.to(self.device) for k, v in batch.items()}
            first = first or batch
            for branch in ("action", "semantic") if isinstance(self.model, CoarsePolicyModel) else ("action",):
                _, parts = Objective(self.model)(batch, branch)
                for key, value in parts.items():
                    totals.setdefault(key, []).append(value)
        result = {f"val_{k}": float(np.mean(v)) for k, v in totals.items()}
        if first is not None:
            result["val_position_mm"] = self.position_error_mm(first)
        result.update(self.align_lateral_mm())
        torch.manual_seed(self.config.seed + self.step)
        return result

    def position_error_mm(self, batch: dict[str, Tensor]) -> float:
        """mm, mean distance of the first 10 generated rows' positions from the demonstrated ones (valid rows)."""
        if isinstance(self.model, CoarsePolicyModel):
            output = self.model.sample(batch)
        else:
            output = self.model(batch, self.model.corrupt(batch["target"]))
        return self._rows_error_mm(batch, output, axes=3)

    def align_lateral_mm(self) -> dict[str, float]:
        """mm per task, the mean lateral (x-y) distance of the first 10 generated rows of align samples from their
        labels (the slots' axes are vertical: the lateral plane of the slot frame), sampled with fixed noise."""
        result = {}
        for task, indices in self.align_probe.items():
            batch = next(iter(DataLoader(torch.utils.data.Subset(self.val_set, indices.tolist()), len(indices))))
            batch = {k: v.to(self.device) for k, v in batch.items()}
            torch.manual_seed(self.config.seed + 2)
            error = self._rows_error_mm(batch, self.model.sample(batch), axes=2)
            if math.isfinite(error):
                result[f"val_align_lateral_mm_{task}"] = error
        return result

    def _rows_error_mm(self, batch: dict[str, Tensor], output: Tensor, axes: int) -> float:
        """mm, the mean distance over the first ``axes`` position axes (3: x y z; 2: x y) of the first 10 rows of
        ``output`` from the batch's targets (valid rows; each sample in its verb's stats); NaN without one."""
        std = [np.atleast_2d(self.normalizer.field_stats("relative_chunk", VERB_IDS[int(v)]).std)[:10, :3]
               for v in batch["verb"].cpu()]
        error = (output[:, :10, :3] - batch["target"][:, :10, :3]) * torch.tensor(np.stack(std), dtype=output.dtype,
                                                                                 device=output.device)
        mask = batch["action_mask"][:, :10]
        return float(error[..., :axes].norm(dim=-1)[mask].mean() * 1e3) if mask.any() else math.nan

    def save(self) -> None:
        if not self.dist.main:
            return
        save_checkpoint(self.output / CHECKPOINT_DIR, kind=self.config.kind, state_dict=self.model.state_dict(),
                        model_config=self.model_config.to_dict(), train_config=self.config.to_dict(),
                        normalizer=self.normalizer, dataset=self.dataset, step=self.step)
        save_optimizers(self.output / RESUME_DIR, self.optimizers, self.step)

    def run(self) -> Path:
        """Train to ``config.steps`` (resuming where a previous run stopped); the checkpoint folder."""
        self.output.mkdir(parents=True, exist_ok=True)
        log = TrainLog(self.output / LOG_FILE) if self.dist.main else None
        from tqdm import tqdm  # noqa: PLC0415 (only a training run draws a bar)

        bar = tqdm(total=self.config.steps, initial=self.step, unit="step", desc=f"train {self.config.kind}",
                   disable=not (self.progress and self.dist.main), dynamic_ncols=True,
                   mininterval=0.1 if sys.stderr.isatty() else 30.0)  # a log file gets a line every 30 s
        window: dict[str, list[float]] = {}
        started, steps_at_start = time.monotonic(), self.step
        try:
            for batch in self.batches():
                if self.step >= self.config.steps:
                    break
                parts = self.update(batch)
                for key, value in parts.items():
                    window.setdefault(f"train_{key}", []).append(value)
                bar.set_postfix({k.removeprefix("train_"): f"{np.mean(v[-50:]):.3g}" for k, v in window.items()
                                 if k != "train_answer_accuracy"}, refresh=False)  # update() draws, by mininterval
                bar.update(1)
                if self.step % self.config.val_every == 0 or self.step == self.config.steps:
                    if log is not None:
                        rate = (self.step - steps_at_start) / max(time.monotonic() - started, 1e-9)
                        row = {"step": self.step, "wall_s": time.monotonic() - started, "steps_per_s": rate,
                               "lr": learning_rate(self.config, self.config.lr, self.step),
                               **{k: float(np.mean(v)) for k, v in window.items() if k in LOG_FIELDS},
                               **self.validate()}
                        log.append(row)
                        bar.write(log.describe(row))
                    window = {}
                if self.step % self.config.checkpoint_every == 0 or self.step == self.config.steps:
                    self.save()
        except KeyboardInterrupt:
            self.save()
            raise
        finally:
            bar.close()
        if self.step >= self.config.steps:
            self.save()
        if log is not None:
            log.plot(self.output / CURVES_FILE)
        return self.output / CHECKPOINT_DIR


class TrainLog:
    """``train_log.csv``: one row per validation pass, appended (a resumed run continues the file)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def append(self, row: dict[str, float]) -> None:
        """One row; a file begun by an earlier version keeps its own columns (a resumed run continues it)."""
        new = not self.path.exists()
        fields = LOG_FIELDS if new else self._header()
        with open(self.path, "a", newline="", encoding="utf-8") as stream:
            writer = csv.DictWriter(stream, fields, extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow({k: row.get(k, "") for k in fields})

    def _header(self) -> tuple[str, ...]:
        with open(self.path, encoding="utf-8") as stream:
            return tuple(next(csv.reader(stream), LOG_FIELDS))

    @staticmethod
    def describe(row: dict[str, float]) -> str:
        shown = [f"{k}={row[k]:.4g}" for k in LOG_FIELDS[4:] if isinstance(row.get(k), float) and math.isfinite(row[k])]
        return f"step {int(row['step'])}: " + " ".join(shown)

    def rows(self) -> list[dict[str, float]]:
        with open(self.path, encoding="utf-8") as stream:
            return [{k: float(v) for k, v in r.items() if k is not None and v not in ("", None)}
                    for r in csv.DictReader(stream)]

    def plot(self, png: Path) -> None:
        """The loss curves (train and validation, per branch) and the sampled position error, to ``png``."""
        import matplotlib  # noqa: PLC0415 (only when a run ends)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415 (as above)

        rows = self.rows()
        if not rows:
            return
        panels = (("action", ("train_action", "val_action")), ("wrench", ("train_wrench", "val_wrench")),
                  ("semantic", ("train_semantic", "val_semantic")), ("position mm", ("val_position_mm",)),
                  ("align lateral mm", tuple(f"val_align_lateral_mm_{task}" for task in ALIGN_TASKS)))
        figure, axes = plt.subplots(1, len(panels), figsize=(4 * len(panels), 3.2))
        for axis, (title, keys) in zip(axes, panels):
            for key in keys:
                points = [(r["step"], r[key]) for r in rows if key in r]
                if points:
                    axis.plot(*zip(*points), label=key.split("_")[-1 if key.startswith("val_align") else 0])
            axis.set_title(title)
            axis.set_xlabel("step")
            axis.set_yscale("log")
            if axis.get_lines():
                axis.legend(fontsize=7)
        figure.tight_layout()
        figure.savefig(png, dpi=100)
        plt.close(figure)
