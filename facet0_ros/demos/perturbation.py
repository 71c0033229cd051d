"""Recovery perturbations (DART-style): bounded offsets of the executed target the expert then recovers from.

In a recovery episode each eligible sub-goal is perturbed with a probability (at least one is); a window
opens a random delay after the sub-goal came in force and lasts a random duration, and every chunk
the refinement slot hands the safety operator in it is offset by one random translation and rotation,
bounded per phase: free space (``hold``, ``rotate``: centimetres), align (millimetres), insertion
(``place``, ``push``, ``press``: a millimetre, lateral only, so the offset never pushes along the
insertion axis, and turning about the vertical only). The safety operator then bounds it like any
target. Each window is announced on ``/demo/perturbation`` when it opens; the dataset masks the
targets applied in it and keeps the recovery after it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from facet0_sim.tasks.spec import TaskSpec
from msg_schemas.wire import Perturbation

FREE_SPACE, ALIGN, INSERT = "free_space", "align", "insert"
PHASE_OF_VERB = {"hold": FREE_SPACE, "rotate": FREE_SPACE, "align": ALIGN, "place": INSERT, "push": INSERT,
                 "press": INSERT}


@dataclass(frozen=True)
class PhaseBounds:
    """The largest offset of a phase: translation m (norm), rotation rad (angle); lateral: no z offset."""

    translation_m: float
    rotation_rad: float
    lateral: bool = False

    def __post_init__(self) -> None:
        if not (0.0 <= self.translation_m <= 0.05 and 0.0 <= self.rotation_rad <= 0.3):
            raise ValueError(f"PhaseBounds: translation {self.translation_m} m, allowed [0, 0.05]; rotation "
                             f"{self.rotation_rad} rad, allowed [0, 0.3]")


@dataclass(frozen=True)
class PerturbationConfig:
    """How recovery episodes are perturbed.

    Args:
        probability: chance that an eligible sub-goal of a recovery episode is perturbed, [0, 1].
        delay_s: (min, max) s after the sub-goal came in force before the window opens.
        duration_s: (min, max) s the window lasts.
        bounds: phase -> its largest offset.
    """

    probability: float = 0.6
    delay_s: tuple[float, float] = (0.2, 1.2)
    duration_s: tuple[float, float] = (0.3, 0.8)
    bounds: tuple[tuple[str, PhaseBounds], ...] = (
        (FREE_SPACE, PhaseBounds(0.02, 0.08)),
        (ALIGN, PhaseBounds(0.003, 0.02)),
        (INSERT, PhaseBounds(0.001, 0.01, lateral=True)),
    )

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"PerturbationConfig.probability = {self.probability}, allowed [0, 1]")
        for name, (low, high) in (("delay_s", self.delay_s), ("duration_s", self.duration_s)):
            if not (0.0 <= low <= high <= 10.0):
                raise ValueError(f"PerturbationConfig.{name} = {(low, high)} s, expected 0 <= min <= max <= 10")
        if self.duration_s[0] <= 0.0:
            raise ValueError(f"PerturbationConfig.duration_s = {self.duration_s}: the window must be non-empty")

    def phase_bounds(self, phase: str) -> PhaseBounds:
        return dict(self.bounds)[phase]


def select_subgoals(draws: np.ndarray, eligible: np.ndarray, probability: float) -> np.ndarray:
    """(N,) bool: the eligible sub-goals whose draw in [0, 1) is below ``probability``, and the eligible one with
    the lowest draw when that leaves none (an episode always has one, if any is eligible)."""
    selected = eligible & (draws < probability)
    if eligible.any() and not selected.any():
        selected[np.flatnonzero(eligible)[np.argmin(draws[eligible])]] = True
    return selected


def offset_target(rows: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """(N, >=6) rows with the translation added and the rotation composed in the base frame (exp(r) R)."""
    out = np.array(rows, dtype=float)
    out[:, :3] += offset[:3]
    turn = pin.exp3(offset[3:6])
    for row in out:
        row[3:6] = pin.log3(turn @ pin.exp3(row[3:6]))
    return out


class RecoveryPerturbation:
    """The perturbation schedule of one recovery episode (the loop's ``ChunkPerturbation``).

    Args:
        spec: the task (its sub-goal chain decides which sub-goals are eligible).
        config: probabilities, timing and bounds.
    """

    def __init__(self, spec: TaskSpec, config: PerturbationConfig | None = None) -> None:
        self.spec = spec
        self.config = config or PerturbationConfig()
        self.marks: list[Perturbation] = []
        self.reset(0)

    def reset(self, seed: int) -> None:
        """A new episode: the schedule is drawn from ``seed`` (the same seed, the same perturbations).

        Each eligible sub-goal is perturbed with ``config.probability``; when the draw leaves none, the
        eligible sub-goal with the lowest draw is, so that a recovery episode always has a perturbation.
        """
        rng = np.random.default_rng([seed, 0x0DA27])
        self._draws = rng.random((len(self.spec.subgoals), 9))
        eligible = np.array([goal.verb in PHASE_OF_VERB for goal in self.spec.subgoals])
        self._selected = select_subgoals(self._draws[:, 0], eligible, self.config.probability)
        self._subgoal = -1
        self._window: Perturbation | None = None
        self._pending: tuple[float, float, np.ndarray] | None = None  # (start, end, offset) drawn for this goal
        self.marks = []

    def apply(self, chunk: np.ndarray, now_s: float, subgoal_index: int) -> tuple[np.ndarray, Perturbation | None]:
        """The chunk to execute at ``now_s`` and the mark of a window that opens now (None otherwise)."""
        if subgoal_index != self._subgoal:
            self._enter(subgoal_index, now_s)
        mark = None
        if self._pending is not None and now_s >= self._pending[0]:
            start, end, offset = self._pending
            self._pending = None
            goal = self.spec.subgoals[min(subgoal_index, len(self.spec.subgoals) - 1)]
            self._window = mark = Perturbation(now_s, end + (now_s - start), tuple(float(v) for v in offset),
                                               subgoal_index, goal.verb)
            self.marks.append(mark)
        window = self._window
        if window is None or not window.covers(now_s):
            return chunk, mark
        out = np.array(chunk, dtype=float)
        out[:, :6] = offset_target(chunk[:, :6], np.asarray(window.offset))
        return out, mark

    def _enter(self, index: int, now_s: float) -> None:
        """A sub-goal came in force: open its window, if it is perturbed, at its drawn delay."""
        self._subgoal, self._window, self._pending = index, None, None
        if index >= len(self.spec.subgoals) or not self._selected[index]:
            return
        draws = self._draws[index]
        low, high = self.config.delay_s
        start = now_s + low + (high - low) * draws[1]
        low, high = self.config.duration_s
        end = start + low + (high - low) * draws[2]
        phase = PHASE_OF_VERB[self.spec.subgoals[index].verb]
        self._pending = (start, end, self._offset(self.config.phase_bounds(phase), draws[3:]))

    @staticmethod
    def _offset(bounds: PhaseBounds, draws: np.ndarray) -> np.ndarray:
        """A translation of norm in [bounds/2, bounds] (a perturbation worth recovering from) and a rotation
        of up to the bound's angle: about a random axis, or about the vertical only for an insertion (a tilt
        there would jam the part rather than test the recovery)."""
        direction = draws[:3] - 0.5
        axis = np.array([draws[4] - 0.5, draws[5] - 0.5, 0.5 - draws[3]])
        if bounds.lateral:
            direction[2] = 0.0
            axis = np.array([0.0, 0.0, 1.0])
        direction /= max(float(np.linalg.norm(direction)), 1e-9)
        axis /= max(float(np.linalg.norm(axis)), 1e-9)
        translation = direction * bounds.translation_m * (0.5 + 0.5 * draws[3])
        return np.concatenate([translation, axis * bounds.rotation_rad * (2.0 * draws[5] - 1.0)])
