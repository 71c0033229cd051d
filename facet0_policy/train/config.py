"""The training configuration (``params/train/NAME.yaml``): a validated frozen dataclass; the model's own
configuration is its ``model`` mapping (fields of CoarseModelConfig or RefinementModelConfig, the
vocabulary and the dataset-derived fields filled in by the trainer)."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from facet0_policy.data.config import ACTION_TARGETS
from facet0_policy.fields import check_known_fields, check_range

KINDS = ("coarse", "refinement")
TIERS = ("fundamental", "precision", "recovery")  # the mixture pyramid's tiers


@dataclass(frozen=True)
class TrainConfig:
    """How a policy is trained.

    Args:
        kind: "coarse" or "refinement" (which model, and the slot its checkpoint serves).
        model: the model configuration's fields (see facet0_policy.model.config).
        steps: optimiser updates in all (both branches together for the coarse model).
        batch_size: samples per update and process.
        lr: the action–wrench branch's (or the refinement model's) peak learning rate.
        semantic_lr: the semantic branch's peak learning rate (coarse).
        semantic_every: every this many updates one is the semantic branch's (5: the paper's 4 : 1; 0: never).
        weight_decay: AdamW's.
        warmup_steps: linear warm-up, then cosine decay to 10 % at ``steps``.
        grad_clip: max gradient norm.
        mixture: tier -> sampling weight (fundamental: pick, hold, rotate; precision: align, place,
            push, press; recovery: samples of perturbed episodes); each tier's samples share its weight.
        val_every: updates between validation passes; val_batches: batches per pass.
        checkpoint_every: updates between checkpoints (also written at the end and on Ctrl-C).
        seed: torch and sampling seed.
        threads: torch intra-op threads (0: all cores).
        workers: DataLoader processes.
        bf16: bf16 autocast in the forward passes (measure: faster for some layers on a CPU, slower for others).
        normalizer_samples: samples the normalisation statistics are fitted on.
        per_row_stats: the relative chunk normalised per row (H, 16) rather than pooled over the rows
            (16,) (see facet0_policy.data.transforms.fit_normalizer).
        per_verb_stats: the relative chunk normalised with its sub-goal verb's own stats as well (an align's or
            a place's sub-millimetre rows at their own scale; fit_normalizer's ``per_verb``).
        action_target: "commanded" (the executed target), "reached" (the TCP pose it led to) or "planned" (the
            tick's own chunk label: a dataset built with ``--labels plan``) as a target row's action
            (facet0_policy.data.sampling.sample_window).
        centre_offsets: the relative chunk's position offsets normalised about their mean (True) or about 0,
            "stay" (False; facet0_policy.data.transforms.fit_normalizer).
        state_noise_m: m, std of a Gaussian offset added (per axis, clipped at 3 std) to the TCP position a
            training sample's state reads; the relative target follows it, so the sample says how to get back
            to the demonstrated path from a pose the demonstrations never visited (0: off). The images are
            not shifted: the model learns to read where the goal is from them and from the task.
        state_noise_probability: the share of training samples that get the offset.
        tag_probability: value refinement only (a run given per-sample labels): the share of a positive frame's
            draws that carry the positive tag in its instruction (the guided branch); its other draws, weighted by
            1 / (1 - tag_probability), and every other frame train the unguided branch, so that branch sees the
            whole data distribution at the data's own weights (1: the unguided branch sees no positive frame).
        target_clip: a target row whose normalised action (or wrench) columns reach beyond this many standard
            deviations does not train them (its mask is cleared); 0: none. Rollouts, unlike demonstrations,
            hold rows far off the statistics the model was fitted on (a target pressed into contact, a handover).
    """

    kind: str
    model: Mapping[str, Any] = field(default_factory=dict)
    steps: int = 20000
    batch_size: int = 32
    lr: float = 3e-4
    semantic_lr: float = 3e-4
    semantic_every: int = 5
    weight_decay: float = 1e-4
    warmup_steps: int = 500
    grad_clip: float = 1.0
    mixture: Mapping[str, float] = field(default_factory=lambda: {"fundamental": 1.0, "precision": 2.0,
                                                                  "recovery": 1.0})
    val_every: int = 500
    val_batches: int = 8
    checkpoint_every: int = 1000
    seed: int = 0
    threads: int = 0
    workers: int = 1
    bf16: bool = False
    normalizer_samples: int = 20000
    per_row_stats: bool = True
    per_verb_stats: bool = False
    action_target: str = "commanded"
    centre_offsets: bool = True
    state_noise_m: float = 0.0
    state_noise_probability: float = 0.5
    tag_probability: float = 0.5
    target_clip: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"TrainConfig.kind = {self.kind!r}, allowed {KINDS}")
        if self.action_target not in ACTION_TARGETS:
            raise ValueError(f"TrainConfig.action_target = {self.action_target!r}, allowed {ACTION_TARGETS}")
        for name, low, high in (("steps", 1, 10**8), ("batch_size", 1, 65536), ("semantic_every", 0, 1000),
                                ("warmup_steps", 0, 10**8), ("val_every", 1, 10**8), ("val_batches", 1, 10**5),
                                ("checkpoint_every", 1, 10**8), ("seed", 0, 2**31 - 1), ("threads", 0, 1024),
                                ("workers", 0, 64), ("normalizer_samples", 1, 10**8)):
            check_range("TrainConfig", name, getattr(self, name), low, high)
        for name in ("lr", "semantic_lr"):
            check_range("TrainConfig", name, getattr(self, name), 1e-8, 1.0)
        check_range("TrainConfig", "weight_decay", self.weight_decay, 0.0, 1.0)
        check_range("TrainConfig", "grad_clip", self.grad_clip, 1e-6, 1e6)
        check_range("TrainConfig", "state_noise_m", self.state_noise_m, 0.0, 0.1)
        check_range("TrainConfig", "state_noise_probability", self.state_noise_probability, 0.0, 1.0)
        check_range("TrainConfig", "tag_probability", self.tag_probability, 0.0, 1.0)
        check_range("TrainConfig", "target_clip", self.target_clip, 0.0, 1000.0)
        unknown = sorted(set(self.mixture) - set(TIERS))
        if unknown:
            raise ValueError(f"TrainConfig.mixture: unknown tier(s) {unknown}, allowed {TIERS}")
        for tier, weight in self.mixture.items():
            check_range("TrainConfig", f"mixture.{tier}", weight, 0.0, 1e6)
        if not any(self.mixture.get(t, 0.0) > 0 for t in TIERS):
            raise ValueError(f"TrainConfig.mixture = {dict(self.mixture)}: at least one tier needs a weight > 0")
        object.__setattr__(self, "model", dict(self.model))
        object.__setattr__(self, "mixture", {t: float(self.mixture.get(t, 0.0)) for t in TIERS})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, raw: Mapping[str, Any], source: str = "train config") -> TrainConfig:
        check_known_fields(cls, raw, source)
        return cls(**raw)

    @classmethod
    def load(cls, path: Path, **overrides: Any) -> TrainConfig:
        """The config in the YAML file ``path``, with ``overrides`` (e.g. steps) applied."""
        with open(path, encoding="utf-8") as stream:
            raw = yaml.safe_load(stream) or {}
        if not isinstance(raw, dict):
            raise ValueError(f"{path}: expected a mapping of TrainConfig fields")
        return cls.from_dict({**raw, **{k: v for k, v in overrides.items() if v is not None}}, str(path))
