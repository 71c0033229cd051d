"""The model configurations: validated frozen dataclasses, stored in every checkpoint (``model_config``).

What a checkpoint's model depends on (``DEPENDS_ON``: the chunk columns, the horizon, the history
length, the image size, the views and the vocabulary) is checked against the cell when it loads.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Self

from facet0_policy.data.transforms import CHUNK_ROTATIONS
from facet0_policy.fields import check_known_fields, check_range
from facet0_policy.interface import CHUNK_COLUMNS, HORIZON, VIEWS

VARIANTS = ("joint", "wrench_input", "action_only")  # the Facet-0 model and the paper's two controls
SCENE_INPUTS = ("views", "privileged")  # what the coarse prefix encodes of the scene
DEPENDS_ON = ("columns", "horizon", "history_length", "image_size", "views", "vocabulary")
RELATIVE_WIDTH = 16  # a relative chunk row: offset 3, 6-D rotation 6, gripper 1, wrench 6
ACTION_WIDTH = 10
STATE_FEATURES = 10  # position 3, 6-D rotation 6, gripper 1


@dataclass(frozen=True)
class EncoderConfig:
    """What both models share: the chunk layout, the inputs and the token width.

    Args:
        columns: the chunk's columns (the contract's chunk_layout).
        horizon: H, rows per chunk.
        history_length: K, wrench history ticks.
        image_size: px, the square camera frames.
        views: the camera views the model reads, in order.
        vocabulary: the closed vocabulary (facet0_policy.model.vocab).
        width: token width.
        heads: attention heads.
        channels: the image encoder's conv widths (four layers).
        grid: the image encoder pools each view to grid x grid tokens (plus one keypoint token).
        chunk_rotation: how the relative chunk's rows hold the rotation: "absolute" (R_k) or "relative"
            (R_k R_t^T; facet0_policy.data.transforms).
    """

    columns: tuple[str, ...] = CHUNK_COLUMNS
    horizon: int = HORIZON
    history_length: int = 10
    image_size: int = 96
    views: tuple[str, ...] = VIEWS
    vocabulary: tuple[str, ...] = ()
    width: int = 128
    heads: int = 4
    channels: tuple[int, ...] = (24, 48, 64, 96)
    grid: int = 3
    chunk_rotation: str = "absolute"

    def check(self, owner: str) -> None:
        check_range(owner, "horizon", self.horizon, 1, 1000)
        check_range(owner, "history_length", self.history_length, 1, 100)
        check_range(owner, "image_size", self.image_size, 16, 512)
        check_range(owner, "width", self.width, 8, 2048)
        check_range(owner, "heads", self.heads, 1, 64)
        check_range(owner, "grid", self.grid, 1, 16)
        if self.width % self.heads:
            raise ValueError(f"{owner}.width = {self.width} is not a multiple of heads = {self.heads}")
        if len(self.channels) != 4 or min(self.channels) < 1:
            raise ValueError(f"{owner}.channels = {self.channels}, expected four positive conv widths")
        if not self.views and getattr(self, "scene_input", "views") == "views":
            raise ValueError(f"{owner}.views is empty")
        if self.chunk_rotation not in CHUNK_ROTATIONS:
            raise ValueError(f"{owner}.chunk_rotation = {self.chunk_rotation!r}, allowed {CHUNK_ROTATIONS}")
        if len(self.vocabulary) < 7:
            raise ValueError(f"{owner}.vocabulary has {len(self.vocabulary)} tokens: build it with task_vocabulary()")


def _tuples(raw: dict[str, Any]) -> dict[str, Any]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in raw.items()}


class _Stored:
    """to_dict / from_dict for a config dataclass (unknown keys are an error naming them)."""

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, raw: dict[str, Any]) -> Self:
        check_known_fields(cls, raw)
        return cls(**_tuples(raw))


@dataclass(frozen=True)
class CoarseModelConfig(EncoderConfig, _Stored):
    """The coarse action–wrench policy (flow matching over the H x 16 relative chunk).

    Args:
        variant: "joint" (the Facet-0 model: wrench history in, wrench target out), "wrench_input"
            (history in, no wrench target: the pi0.5+F control) or "action_only" (neither: pi0.5).
        prefix_layers: blocks of the shared vision–language prefix (the action expert and the
            semantic path have as many: each of their blocks reads the prefix block of its depth).
        expert_width_ratio: the action expert's MLP width over ``width``.
        instruction_length: tokens of the task instruction.
        answer_length: tokens of the semantic answer sequence.
        max_subgoals: sub-goal indices the sub-goal token knows.
        flow_steps: Euler steps from tau = 1 to 0 at inference.
        lambda_pre: the wrench term's weight in L_AW (the paper's 0.1).
        tau_alpha, tau_beta: tau ~ Beta(alpha, beta) in training (the paper's Beta(1.5, 1)).
        inference_noise: the scale of the noise the cell's decisions start from, [0, 1]: 0 integrates from
            the centre of the noise distribution, so consecutive decisions on nearly the same observation
            give nearly the same chunk (no switching between modes, e.g. the two grasp twins, at every
            decision); 1 samples the learned distribution.
        scene_input: what the prefix sees of the scene: "views" (the camera views' tokens) or "privileged"
            (one token per group of the privileged scene features, facet0_policy.interface.scene; no views:
            the privileged-state student, an upper bound for the image policy, never the default policy).
    """

    variant: str = "joint"
    prefix_layers: int = 3
    expert_width_ratio: int = 2
    instruction_length: int = 12
    answer_length: int = 32
    max_subgoals: int = 8
    flow_steps: int = 10
    lambda_pre: float = 0.1
    tau_alpha: float = 1.5
    tau_beta: float = 1.0
    inference_noise: float = 0.0
    scene_input: str = "views"

    def __post_init__(self) -> None:
        if self.scene_input not in SCENE_INPUTS:
            raise ValueError(f"CoarseModelConfig.scene_input = {self.scene_input!r}, allowed {SCENE_INPUTS}")
        self.check("CoarseModelConfig")
        check_range("CoarseModelConfig", "inference_noise", self.inference_noise, 0.0, 1.0)
        if self.variant not in VARIANTS:
            raise ValueError(f"CoarseModelConfig.variant = {self.variant!r}, allowed {VARIANTS}")
        check_range("CoarseModelConfig", "prefix_layers", self.prefix_layers, 1, 48)
        check_range("CoarseModelConfig", "flow_steps", self.flow_steps, 1, 1000)
        check_range("CoarseModelConfig", "lambda_pre", self.lambda_pre, 0.0, 100.0)
        check_range("CoarseModelConfig", "tau_alpha", self.tau_alpha, 0.01, 100.0)
        check_range("CoarseModelConfig", "tau_beta", self.tau_beta, 0.01, 100.0)
        check_range("CoarseModelConfig", "instruction_length", self.instruction_length, 1, 256)
        check_range("CoarseModelConfig", "answer_length", self.answer_length, 4, 256)

    @property
    def privileged(self) -> bool:
        """The model reads the privileged scene features instead of the views."""
        return self.scene_input == "privileged"

    @property
    def wrench_input(self) -> bool:
        return self.variant in ("joint", "wrench_input")

    @property
    def wrench_target(self) -> bool:
        return self.variant == "joint"


@dataclass(frozen=True)
class RefinementModelConfig(EncoderConfig, _Stored):
    """The 20 Hz refinement expert: a direct correction of the coarse chunk from its own wrist-view encoding.

    Args:
        layers: transformer blocks over [wrist tokens | state | wrench | sub-goal | chunk rows].
        views: the views it encodes (default: the wrist view only, to fit the 25 ms budget).
        coarse_noise: the training corruption of the coarse chunk, in normalised units (std of a
            per-chunk offset; a quarter of it again per row).
    """

    views: tuple[str, ...] = ("wrist",)
    layers: int = 2
    max_subgoals: int = 8
    coarse_noise: float = 0.5
    expert_width_ratio: int = 2

    def __post_init__(self) -> None:
        self.check("RefinementModelConfig")
        check_range("RefinementModelConfig", "layers", self.layers, 1, 48)
        check_range("RefinementModelConfig", "coarse_noise", self.coarse_noise, 0.0, 10.0)
