"""Model inputs as arrays, one function per source: a training sample (the dataset) and a decision (the cell).

Both paths end in :func:`features`, so a model sees in the cell exactly what it was trained on:

- ``images`` (V, S, S, 3) uint8 in the model's view order, or for a model whose scene input is ``privileged``
  ``scene`` (SCENE_WIDTH,) the privileged scene features (facet0_policy.interface.scene) instead;
- ``state`` (10,) the kinematic state in a continuous form: normalised position, the 6-D rotation
  (first two columns of R, which has no wrap at pi) and the normalised gripper opening;
- ``wrench_history`` (K, 6) normalised, 0 where masked, with ``wrench_history_mask`` (K,);
- ``subgoal`` the sub-goal index and ``verb`` its verb id (0: none), the action path's sub-goal token;
- ``instruction`` (L,) the task-level instruction's token ids.

A training sample adds ``target`` (H, 16) the normalised relative chunk with ``action_mask`` and
``wrench_mask`` (H,), and ``answer`` the semantic answer sequence (current sub-task, next instruction).
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from facet0_policy.data.transforms import relative_chunk
from facet0_policy.interface import Normalizer, PolicyObservation, exp3
from facet0_policy.interface.scene import SCENE_WIDTH
from facet0_policy.model.config import EncoderConfig
from facet0_policy.model.vocab import Tokenizer

VERB_IDS = ("", "pick", "hold", "rotate", "align", "place", "push", "press")  # the sub-goal token's verbs (0: none)
REQUIRED_STATS = ("kinematic_state", "wrench_history", "relative_chunk")


def state_features(normalizer: Normalizer, state: np.ndarray) -> np.ndarray:
    """(10,) float32: normalised position, 6-D rotation, normalised gripper opening.

    Args:
        normalizer: with ``kinematic_state`` stats.
        state: (7,) [x y z, rx ry rz, opening].
    """
    normalised = normalizer.normalize("kinematic_state", state)
    rotation = exp3(state[3:6])
    return np.concatenate([normalised[:3], rotation[:, 0], rotation[:, 1], normalised[6:7]]).astype(np.float32)


def verb_id(verb: str) -> int:
    return VERB_IDS.index(verb) if verb in VERB_IDS else 0


def features(config: EncoderConfig, normalizer: Normalizer, tokenizer: Tokenizer, *, images: Mapping[str, np.ndarray],
             state: np.ndarray, wrench_history: np.ndarray, wrench_mask: np.ndarray, subgoal_index: int, verb: str,
             instruction: str, instruction_length: int = 12, max_subgoals: int = 8,
             scene: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The model inputs of one decision or sample (see the module docstring); a model whose scene input is
    ``privileged`` reads ``scene`` (SCENE_WIDTH,) instead of the views (ValueError without a finite one)."""
    history = np.where(wrench_mask[:, None], normalizer.normalize("wrench_history", wrench_history), 0.0)
    if getattr(config, "scene_input", "views") == "privileged":
        if scene is None or scene.shape != (SCENE_WIDTH,) or not np.all(np.isfinite(scene)):
            raise ValueError(f"the model reads the privileged scene features: expected ({SCENE_WIDTH},) finite, "
                             f"got {None if scene is None else scene.shape}")
        visual = {"scene": np.asarray(scene, np.float32)}
    else:
        visual = {"images": np.stack([_frame(images, v, config.image_size) for v in config.views])}
    return {
        **visual,
        "state": state_features(normalizer, state),
        "wrench_history": history.astype(np.float32),
        "wrench_history_mask": np.asarray(wrench_mask, bool),
        "subgoal": np.int64(min(max(subgoal_index, 0), max_subgoals - 1)),
        "verb": np.int64(verb_id(verb)),
        "instruction": tokenizer.encode(instruction, instruction_length),
    }


def _frame(images: Mapping[str, np.ndarray], view: str, size: int) -> np.ndarray:
    frame = images.get(view)
    if frame is None:  # the nodes hold on a missing view; a missing frame here is a zero image
        return np.zeros((size, size, 3), np.uint8)
    if frame.shape != (size, size, 3):
        raise ValueError(f"view {view!r}: frame {frame.shape}, the model reads ({size}, {size}, 3)")
    return frame


def observation_features(config: EncoderConfig, normalizer: Normalizer, tokenizer: Tokenizer,
                         observation: PolicyObservation, instruction_length: int = 12,
                         max_subgoals: int = 8) -> dict[str, np.ndarray]:
    """The model inputs of a decision in the cell."""
    verb = observation.subgoal.verb if observation.subgoal is not None else ""
    return features(config, normalizer, tokenizer, images=observation.images, state=observation.kinematic_state,
                    wrench_history=observation.wrench_history, wrench_mask=observation.wrench_mask,
                    subgoal_index=observation.subgoal_index, verb=verb, instruction=observation.instruction,
                    instruction_length=instruction_length, max_subgoals=max_subgoals,
                    scene=observation.scene_features)


def sample_features(config: EncoderConfig, normalizer: Normalizer, tokenizer: Tokenizer, sample: Mapping[str, Any],
                    instruction_length: int = 12, max_subgoals: int = 8, answer_length: int = 32
                    ) -> dict[str, np.ndarray]:
    """The model inputs and targets of a dataset sample (``SampleDataset.sample``, physical units)."""
    out = features(config, normalizer, tokenizer, images=sample.get("images", {}), state=sample["state"],
                   wrench_history=sample["wrench_history"], wrench_mask=sample["wrench_history_mask"],
                   subgoal_index=int(sample["subgoal_index"]), verb=sample["verb"],
                   instruction=sample["instruction"], instruction_length=instruction_length,
                   max_subgoals=max_subgoals, scene=sample.get("scene"))
    target = normalizer.normalize("relative_chunk",
                                  relative_chunk(sample["state"], sample["target"], config.chunk_rotation),
                                  sample["verb"])
    out.update(target=target.astype(np.float32), action_mask=np.asarray(sample["action_mask"], bool),
               wrench_mask=np.asarray(sample["wrench_mask"], bool),
               answer=tokenizer.answer(sample.get("subgoal_instruction", sample["verb"]), sample["next_instruction"],
                                       answer_length))
    return out
