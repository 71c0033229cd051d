"""The learned backends: ``flow`` (the coarse policy: flow matching over the action–wrench chunk) and
``flow-refine`` (the 20 Hz refinement expert), each built from a checkpoint folder.

A backend loads its checkpoint when it is built (the node's configure transition), refusing one
whose model depends on another chunk layout, horizon or vocabulary, and runs one warm-up decision
so that the first real decision is not the slow one. Inference runs at batch 1 on
``INFERENCE_THREADS`` torch threads: the policy processes leave the other core to the 200 Hz loop.
The flow starts from ``inference_noise`` times the noise (the checkpoint's model config; 0 by
default: the centre), seeded per trial (``reset()``), so a seeded trial replays.
"""
from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
import torch

from facet0_policy.checkpoint import Checkpoint, load_checkpoint
from facet0_policy.data.transforms import denormalize_chunk, relative_chunk
from facet0_policy.interface import (
    CHUNK_COLUMNS,
    WRENCH_COLUMNS,
    BackendConfig,
    BackendEntry,
    MissingInput,
    PolicyObservation,
)
from facet0_policy.interface.scene import SCENE_WIDTH
from facet0_policy.model.coarse import CoarsePolicyModel, Guidance
from facet0_policy.model.config import CoarseModelConfig, RefinementModelConfig
from facet0_policy.model.inputs import REQUIRED_STATS, observation_features
from facet0_policy.model.refinement import RefinementModel
from facet0_policy.model.vocab import POSITIVE_TAG, Tokenizer, tagged

INFERENCE_THREADS = 1
_LOG = logging.getLogger("facet0.policy")


def open_checkpoint(config: BackendConfig, kind: str) -> Checkpoint:
    """The backend's checkpoint, checked against the cell's chunk layout (CheckpointError naming the field)."""
    if not config.checkpoint:
        raise ValueError(f"the {kind} backend needs a checkpoint: set the node's `checkpoint` parameter to a "
                         "checkpoint folder (or run `facet0 ... --policy NAME`, which names the shipped ones)")
    return load_checkpoint(config.checkpoint, kind=kind, expect={"columns": list(CHUNK_COLUMNS),
                                                                  "horizon": config.horizon},
                           required_stats=REQUIRED_STATS, log=_LOG.info)


def _verb(observation: PolicyObservation) -> str | None:
    """The verb of the observation's sub-goal (the chunk stats of its own where the checkpoint has them)."""
    return observation.subgoal.verb if observation.subgoal is not None else None


def _device(name: str) -> torch.device:
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {name!r}: torch sees no CUDA device on this machine (use device: cpu)")
    return device


class _LearnedBackend:
    """What both learned backends share: the checkpoint, the model inputs of a decision, the seeded generator."""

    kind = ""

    def __init__(self, config: BackendConfig, model_type: type, config_type: type) -> None:
        torch.set_num_threads(INFERENCE_THREADS)
        self.checkpoint = open_checkpoint(config, self.kind)
        self.model_config = config_type.from_dict(self.checkpoint.model_config)
        self.device = _device(config.device)
        self.model = model_type(self.model_config)
        self.model.load_state_dict(self.checkpoint.state_dict)
        self.model.to(self.device).eval()
        self.normalizer = self.checkpoint.normalizer
        self.tokenizer = Tokenizer(self.model_config.vocabulary)
        self.generator = torch.Generator(self.device)
        self.reset()

    def reset(self) -> None:
        self.generator.manual_seed(0)

    def _batch(self, observation: PolicyObservation) -> dict[str, torch.Tensor]:
        if not observation.state_valid:
            raise MissingInput("kinematic state stale or missing")
        if getattr(self.model_config, "privileged", False) and observation.scene_features is None:
            raise MissingInput("no fresh privileged /sim/expert_view (the scene features)")
        fresh = dict(zip(observation.views, observation.image_mask))
        stale = [v for v in self.model_config.views if v not in observation.images or not fresh.get(v, False)]
        if stale:
            raise MissingInput(f"no fresh frame from {', '.join(stale)}")
        lengths = {k: getattr(self.model_config, k) for k in ("instruction_length", "max_subgoals")
                   if hasattr(self.model_config, k)}
        features = observation_features(self.model_config, self.normalizer, self.tokenizer, observation, **lengths)
        return {k: torch.from_numpy(np.asarray(v))[None].to(self.device) for k, v in features.items()}

    def _absolute(self, observation: PolicyObservation, output: torch.Tensor) -> np.ndarray:
        return denormalize_chunk(self.normalizer, observation.kinematic_state, output[0].float().cpu().numpy(),
                                 _verb(observation), self.model_config.chunk_rotation)

    def describe(self) -> dict[str, Any]:
        return {"checkpoint": str(self.checkpoint.path), "step": self.checkpoint.provenance.get("step"),
                "code_version": self.checkpoint.provenance.get("code_version")}


class FlowBackend(_LearnedBackend):
    """The coarse policy: the observation encoded once, then ``flow_steps`` Euler steps of the action expert (with
    ``guidance_scale`` > 0, each step runs both branches of classifier-free guidance in one batch)."""

    kind = "coarse"
    privileged = False  # the entry's: whether the node gives it the privileged view (FLOW_STATE) or not (FLOW)

    def __init__(self, config: BackendConfig) -> None:
        super().__init__(config, CoarsePolicyModel, CoarseModelConfig)
        if self.model_config.privileged != self.privileged:
            right = "flow-state" if self.model_config.privileged else "flow"
            raise ValueError(f"checkpoint {config.checkpoint} is a {self.model_config.scene_input}-scene model: "
                             f"load it with the {right!r} backend")
        self.guidance_scale = config.guidance_scale
        if self.guidance_scale > 0 and POSITIVE_TAG not in self.model_config.vocabulary:
            raise ValueError(f"guidance_scale = {self.guidance_scale}: checkpoint {config.checkpoint} was not trained "
                             f"with the positive tag {POSITIVE_TAG!r} (value refinement, `facet0 refine`); set "
                             "guidance_scale: 0.0 for it")
        warm_up(self)

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        batch = self._batch(observation)
        guidance = None
        if self.guidance_scale > 0:
            ids = self.tokenizer.encode(tagged(observation.instruction), self.model_config.instruction_length)
            guidance = Guidance(torch.from_numpy(ids)[None].to(self.device), self.guidance_scale)
        with torch.inference_mode():
            output = self.model.sample(batch, generator=self.generator, noise_scale=self.model_config.inference_noise,
                                       guidance=guidance)
        chunk = self._absolute(observation, output)
        if not self.model_config.wrench_target:
            chunk[:, WRENCH_COLUMNS] = 0.0  # an ablation predicts no wrench: the column is zero, not a guess
        return chunk


class FlowStateBackend(FlowBackend):
    """The privileged-state student: the coarse policy reading the privileged scene features (from
    ``/sim/expert_view``) instead of the views; an upper bound for the image policy, never the default."""

    privileged = True


class FlowRefineBackend(_LearnedBackend):
    """The refinement expert: the coarse chunk (advanced to the decision) plus its learned correction."""

    kind = "refinement"

    def __init__(self, config: BackendConfig) -> None:
        super().__init__(config, RefinementModel, RefinementModelConfig)
        warm_up(self)

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        if observation.coarse_chunk is None:
            raise MissingInput("no coarse chunk to refine")
        batch = self._batch(observation)
        coarse = self.normalizer.normalize("relative_chunk",
                                           relative_chunk(observation.kinematic_state, observation.coarse_chunk,
                                                          self.model_config.chunk_rotation),
                                           _verb(observation))
        with torch.inference_mode():
            output = self.model(batch, torch.from_numpy(coarse.astype(np.float32))[None].to(self.device))
        return self._absolute(observation, output)


def warm_up(backend: FlowBackend | FlowRefineBackend) -> None:
    """One decision on a synthetic observation (tool down at the origin, grey frames), then a fresh trial."""
    config = backend.model_config
    size, history = config.image_size, config.history_length
    state = np.array([0.4, 0.0, 0.3, math.pi, 0.0, 0.0, 1.0])
    coarse = np.tile(np.concatenate([state, np.zeros(6)]), (config.horizon, 1))
    observation = PolicyObservation(
        time_s=0.0, images={v: np.full((size, size, 3), 128, np.uint8) for v in config.views},
        image_age_s={v: 0.0 for v in config.views}, image_mask=np.ones(len(config.views), bool), instruction="",
        subgoal=None, subgoal_index=0, task_rotation=np.eye(3), kinematic_state=state, state_valid=True,
        wrench_ticks_s=np.zeros(history), wrench_history=np.zeros((history, 6)), wrench_mask=np.ones(history, bool),
        coarse_chunk=coarse, views=tuple(config.views),
        scene_features=np.zeros(SCENE_WIDTH, np.float32) if getattr(config, "privileged", False) else None)
    backend.infer(observation)
    backend.reset()


FLOW = BackendEntry(FlowBackend, description="coarse flow-matching policy over the action–wrench chunk "
                                             "(needs `checkpoint`)")
FLOW_STATE = BackendEntry(FlowStateBackend, privileged=True, cameras=False,
                          description="privileged learned: the coarse flow policy on the privileged scene features "
                                      "of /sim/expert_view instead of the views (needs `checkpoint`)")
FLOW_REFINE = BackendEntry(FlowRefineBackend, description="20 Hz refinement expert: a learned correction of the "
                                                          "coarse chunk near contact (needs `checkpoint`)")
