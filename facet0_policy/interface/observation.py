"""What a policy sees at one decision (:class:`PolicyObservation`, arrays only) and the data timeline its wrench
history is sampled on.

The observation owns every array it carries (all writable, none shared with another observation
or with a message buffer), so a policy may transform them in place. The wrench history is the
``/ft/wrench`` sample at or before each of the last K ticks of the 15 Hz data timeline
(:func:`data_ticks`, never later than the decision time), with a mask of the ticks that have a
sample no older than a maximum gap (:class:`WrenchRing`); the ROS assembler and the dataset
builder sample it the same way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from facet0_policy.interface.chunk import DATA_RATE_HZ

if TYPE_CHECKING:  # stdlib-only data, but its package imports mujoco: annotation only
    from facet0_sim.tasks.spec import SubGoal

VIEWS = ("scene_left", "scene_right", "wrist")  # the camera views, in the contract's order
KINEMATIC_STATE = ("x", "y", "z", "rx", "ry", "rz", "gripper")  # the 7-D state, = the executable columns
WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
_TICK_EPS = 1e-9  # a decision exactly on a tick (up to float error) counts that tick


@dataclass(frozen=True)
class PolicyObservation:
    """What a policy sees at one decision (time ``time_s``, s on the node's clock).

    Args:
        time_s: the decision time, s.
        images: view -> (H, W, 3) uint8 RGB, the latest frame, writable and owned (absent if none arrived yet).
        image_age_s: view -> s since that frame's stamp (inf if none).
        image_mask: (V,) bool in ``views`` order, the frame exists and is fresh.
        instruction: the task instruction ("" before one arrives).
        subgoal: the sub-goal in force (verb, instruction, force axes, setpoint, F_max; None before one arrives).
        subgoal_index: its position in the task's chain (-1 before one arrives).
        task_rotation: (3, 3) the sub-goal's task frame in the base frame for this trial (identity before one arrives).
        kinematic_state: (7,) [x y z m, rx ry rz rad (rotation vector), gripper opening fraction] (zeros when invalid).
        state_valid: the TCP pose and the gripper state exist and are fresh.
        wrench_ticks_s: (K,) s, the data-timeline ticks of the history, oldest first.
        wrench_history: (K, 6) N, N·m in the sensor frame, the sample at or before each tick (0 where masked:
            missing, never zero force).
        wrench_mask: (K,) bool, the ticks that have a sample.
        coarse_chunk: (H, 13) the coarse chunk advanced to this decision (refinement input), or None.
        privileged: opaque, the sim's privileged view for the scripted backend only (a
            ``facet0_sim.expert.ExpertObservation``); None for every other backend.
        scene_features: (SCENE_WIDTH,) float32, the privileged scene features
            (:func:`facet0_policy.interface.scene.scene_features`) a privileged learned backend reads instead of
            the views; None where the node has no fresh privileged view (or the backend is not privileged).
        views: the camera views, in ``image_mask`` order.
    """

    time_s: float
    images: Mapping[str, np.ndarray]
    image_age_s: Mapping[str, float]
    image_mask: np.ndarray
    instruction: str
    subgoal: SubGoal | None
    subgoal_index: int
    task_rotation: np.ndarray
    kinematic_state: np.ndarray
    state_valid: bool
    wrench_ticks_s: np.ndarray
    wrench_history: np.ndarray
    wrench_mask: np.ndarray
    coarse_chunk: np.ndarray | None = None
    privileged: Any = None
    views: tuple[str, ...] = VIEWS
    scene_features: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = self.wrench_mask.shape
        if self.wrench_history.shape != (*k, 6) or self.wrench_ticks_s.shape != k or len(k) != 1:
            raise ValueError(
                f"PolicyObservation: wrench_history {self.wrench_history.shape}, wrench_mask "
                f"{self.wrench_mask.shape}, wrench_ticks_s {self.wrench_ticks_s.shape}: expected (K, 6), (K,), (K,)"
            )
        if self.kinematic_state.shape != (7,) or self.task_rotation.shape != (3, 3):
            raise ValueError(f"PolicyObservation: kinematic_state {self.kinematic_state.shape}, task_rotation "
                             f"{self.task_rotation.shape}: expected (7,), (3, 3)")
        if self.image_mask.shape != (len(self.views),):
            raise ValueError(f"PolicyObservation: image_mask {self.image_mask.shape} for views {self.views}")

    def stale_views(self) -> tuple[str, ...]:
        """The views without a fresh frame."""
        return tuple(v for v, ok in zip(self.views, self.image_mask) if not ok)


def data_ticks(decision_time_s: float, count: int, rate_hz: float = DATA_RATE_HZ) -> np.ndarray:
    """(count,) s, the last ``count`` ticks of the data timeline at or before ``decision_time_s``, oldest first.

    Args:
        decision_time_s: s.
        count: K.
        rate_hz: Hz, the timeline (ticks at whole multiples of 1 / rate_hz).
    """
    last = math.floor(decision_time_s * rate_hz + _TICK_EPS)
    return np.arange(last - count + 1, last + 1, dtype=np.float64) / rate_hz


class WrenchRing:
    """The latest ``capacity`` wrench samples in arrays allocated once, resampled on demand.

    Each sample is written twice (at ``i`` and ``i + capacity``) so the retained samples are always
    one contiguous, time-ordered slice: appends are O(1) and resampling is a ``searchsorted``.

    Args:
        capacity: samples kept (size it for the stream rate times the history span).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise ValueError(f"WrenchRing.capacity = {capacity}, expected >= 2")
        self.capacity = capacity
        self._stamps = np.full(2 * capacity, -np.inf)
        self._wrenches = np.zeros((2 * capacity, 6))
        self._written = 0
        self.rejected = 0  # non-finite or not newer than the last sample

    def clear(self) -> None:
        self._written = 0

    def append(self, stamp_s: float, wrench: np.ndarray) -> bool:
        """Keep one sample; False (and not kept) if it is non-finite or not newer than the last one.

        Args:
            stamp_s: s.
            wrench: (6,) N, N·m.
        """
        last = self._stamps[(self._written - 1) % self.capacity] if self._written else -math.inf
        if not (math.isfinite(stamp_s) and stamp_s > last and np.all(np.isfinite(wrench))):
            self.rejected += 1
            return False
        slot = self._written % self.capacity
        for index in (slot, slot + self.capacity):
            self._stamps[index] = stamp_s
            self._wrenches[index] = wrench
        self._written += 1
        return True

    def __len__(self) -> int:
        return min(self._written, self.capacity)

    def _window(self) -> slice:
        end = self._written % self.capacity + self.capacity
        return slice(end - len(self), end)

    def latest_stamp(self) -> float:
        """s, the newest sample's stamp (-inf when empty)."""
        return float(self._stamps[self._window()][-1]) if len(self) else -math.inf

    def resample(self, ticks_s: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The sample at or before each tick: ((K, 6) N, N·m, (K,) bool valid), new arrays.

        A tick is valid when a retained sample lies in [tick - max_gap_s, tick]; invalid rows are 0
        (missing, to be masked, never read as zero force). Samples after a tick are never used.

        Args:
            ticks_s: (K,) s, increasing.
            max_gap_s: s, the oldest sample a tick may use.
        """
        window = self._window()
        stamps, wrenches = self._stamps[window], self._wrenches[window]
        if stamps.size == 0:
            return np.zeros((ticks_s.size, 6)), np.zeros(ticks_s.shape, bool)
        index = np.searchsorted(stamps, ticks_s, side="right") - 1
        found = index >= 0
        chosen = np.where(found, index, 0)
        valid = found & (ticks_s - stamps[chosen] <= max_gap_s)
        return np.where(valid[:, None], wrenches[chosen], 0.0), valid
