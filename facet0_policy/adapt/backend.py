"""``local-actor``: the adapted local actor in the refinement slot (bounded local adaptation).

Each 20 Hz decision encodes the observation with the frozen coarse model (h^c, then the FACET token), reads the
kinematic state, the latest wrench and the coarse chunk's current row (the frozen reference a~_t), and emits one
absolute target a_t inside the task box: the chunk holds it on every row (a single-step command), with the
predicted next wrench in the wrench columns (never commanded). The rotation follows the reference (the task's
action space is position and gripper, ``facet0_policy.adapt.data.TASK_MASK``). The backend's ``checkpoint`` is an
adapted folder (``facet0 adapt``); its ``exploration_std`` adds seeded Gaussian noise to the normalised action
while online episodes are collected.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch

from facet0_policy.adapt.actor import ActorInput, from_box, to_box
from facet0_policy.adapt.data import TASK_MASK
from facet0_policy.adapt.train import AdaptedActor
from facet0_policy.flow_backend import INFERENCE_THREADS, FlowBackend
from facet0_policy.interface import BackendConfig, BackendEntry, MissingInput, PolicyObservation

_ROTATION = slice(3, 6)


class LocalActorBackend:
    """See the module docstring."""

    def __init__(self, config: BackendConfig) -> None:
        torch.set_num_threads(INFERENCE_THREADS)
        if not config.checkpoint:
            raise ValueError("the local-actor backend needs a checkpoint: an adapted actor's folder (facet0 adapt)")
        self.adapted = AdaptedActor.load(config.checkpoint)
        self.coarse = FlowBackend(BackendConfig(task=config.task, horizon=config.horizon,
                                                row_period_s=config.row_period_s,
                                                checkpoint=self.adapted.coarse_checkpoint, device=config.device))
        self.horizon = config.horizon
        self.box = (torch.from_numpy(self.adapted.a_min).float(), torch.from_numpy(self.adapted.a_max).float())
        self.mask = TASK_MASK.astype(bool)
        self.generator = torch.Generator()
        self.reset()

    def reset(self) -> None:
        self.generator.manual_seed(0)
        self.coarse.reset()

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        if observation.coarse_chunk is None:
            raise MissingInput("no coarse chunk: the local actor reads its current row as the reference")
        batch = self.coarse._batch(observation)
        normalizer = self.coarse.normalizer
        reference = np.asarray(observation.coarse_chunk[0, :7], np.float64)
        with torch.inference_mode():
            facet = self.adapted.bottleneck(self.coarse.model.representation(self.coarse.model.context(batch)))
            inputs = ActorInput(facet, _row(normalizer.normalize("kinematic_state", observation.kinematic_state)),
                                _row(normalizer.normalize("wrench_history", observation.wrench_history[-1])),
                                from_box(_row(reference), *self.box))
            action, wrench = self.adapted.actor(self.adapted.actor.features(inputs))
            if self.adapted.exploration_std > 0:
                noise = torch.randn(action.shape, generator=self.generator) * self.adapted.exploration_std
                action = (action + noise).clamp(-1.0, 1.0)
            target = to_box(action, *self.box)[0].double().numpy()
        target[~self.mask] = reference[~self.mask]
        predicted = normalizer.denormalize("wrench_history", wrench[0].double().numpy())
        return np.tile(np.concatenate([target, predicted]), (self.horizon, 1))

    def describe(self) -> dict[str, Any]:
        return {"coarse_checkpoint": self.adapted.coarse_checkpoint, "exploration_std": self.adapted.exploration_std}


def _row(values: np.ndarray) -> torch.Tensor:
    return torch.from_numpy(np.asarray(values, np.float32))[None]


LOCAL_ACTOR = BackendEntry(LocalActorBackend, description="the adapted local actor in the refinement slot: one "
                                                          "bounded absolute target per decision (needs `checkpoint`)",
                           views=("scene_left", "scene_right", "wrist"))  # h^c: the coarse model's views
