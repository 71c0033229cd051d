"""The safety operator S_task: clips, rate-limits, canonicalises and gates each 7-D target (pure core)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from facet0_ros.control.interpolation import (
    TARGET_DIM,
    InterpolatorConfig,
    canonical_rotation_vector,
)

TARGET_COLUMNS = ("x", "y", "z", "rx", "ry", "rz", "gripper")
EVENT_KINDS = (
    "rejected_length",  # wrong-length target: the previous safe target holds
    "rejected_nonfinite",  # NaN/Inf in the target: the previous safe target holds
    "rotation_canonicalised",  # the requested rotation vector had an angle > pi and was rewritten
    "workspace_clip",  # a position coordinate was clipped to the workspace box
    "spatial_gate",  # the keep-out rule moved the target (free-space sub-goals only)
    "translation_limit",  # the per-step translation was limited
    "rotation_limit",  # the per-step rotation was limited
    "gripper_clip",  # the gripper command was clipped to [0, 1]
    "protective_stop",  # a stop was requested, or a chunk was withheld while it is in force
    "protective_stop_reset",  # the stop was cleared; the next chunk is stepped from the measured state
)


def _vector3(owner: str, name: str, value: tuple[float, ...]) -> None:
    if len(value) != 3 or not np.all(np.isfinite(value)):
        raise ValueError(f"{owner}.{name} = {value!r} must be 3 finite numbers (m)")


@dataclass(frozen=True)
class SafetyConfig:
    """Per-task limits of the safety operator.

    Args:
        workspace_min: (3,) m, lower corner of the workspace box in the base frame.
        workspace_max: (3,) m, upper corner; each coordinate > the matching workspace_min.
        max_step_translation: m, the most the safe target may translate per decision step, (0, 0.1].
        max_step_rotation: rad, the most it may rotate per decision step, (0, 0.5].
        keep_out_min: (3,) m, lower corner of the keep-out box above the chassis, or None (no gate).
        keep_out_max: (3,) m, upper corner; its z is the height free-space targets stay above.
        smoothing: the jerk-limited interpolation the 200 Hz loop follows between decisions.
    """

    workspace_min: tuple[float, float, float] = (0.2, -0.5, 0.0)
    workspace_max: tuple[float, float, float] = (0.8, 0.5, 0.6)
    max_step_translation: float = 0.01
    max_step_rotation: float = 0.1
    keep_out_min: tuple[float, float, float] | None = None
    keep_out_max: tuple[float, float, float] | None = None
    smoothing: InterpolatorConfig = field(default_factory=InterpolatorConfig)

    def __post_init__(self) -> None:
        _vector3("SafetyConfig", "workspace_min", self.workspace_min)
        _vector3("SafetyConfig", "workspace_max", self.workspace_max)
        if not np.all(np.subtract(self.workspace_max, self.workspace_min) > 0.0):
            raise ValueError(f"SafetyConfig.workspace_max {self.workspace_max} must exceed "
                             f"workspace_min {self.workspace_min} on every axis")
        if not 0.0 < self.max_step_translation <= 0.1:
            raise ValueError(f"SafetyConfig.max_step_translation {self.max_step_translation} m out of range (0, 0.1]")
        if not 0.0 < self.max_step_rotation <= 0.5:
            raise ValueError(f"SafetyConfig.max_step_rotation {self.max_step_rotation} rad out of range (0, 0.5]")
        self._check_keep_out()

    def _check_keep_out(self) -> None:
        if (self.keep_out_min is None) != (self.keep_out_max is None):
            raise ValueError(f"SafetyConfig.keep_out_min {self.keep_out_min} and keep_out_max "
                             f"{self.keep_out_max} must both be set or both be None")
        if self.keep_out_min is None:
            return
        _vector3("SafetyConfig", "keep_out_min", self.keep_out_min)
        _vector3("SafetyConfig", "keep_out_max", self.keep_out_max)
        if not np.all(np.subtract(self.keep_out_max, self.keep_out_min) > 0.0):
            raise ValueError(f"SafetyConfig.keep_out_max {self.keep_out_max} must exceed keep_out_min "
                             f"{self.keep_out_min} on every axis")
        if not self.keep_out_max[2] < self.workspace_max[2]:
            raise ValueError(f"SafetyConfig.keep_out_max z {self.keep_out_max[2]} m must be below "
                             f"workspace_max z {self.workspace_max[2]} m (else free space cannot pass over it)")

    @property
    def gated(self) -> bool:
        return self.keep_out_min is not None


@dataclass(frozen=True)
class SafetyEvent:
    """One intervention: ``kind`` of EVENT_KINDS on ``field`` (a column name, "xyz" or "rotation")."""

    kind: str
    field: str
    requested: float
    applied: float


@dataclass(frozen=True)
class SafetyOutput:
    """The applied target (7,) [x y z rx ry rz gripper] (m, rad, opening) and the interventions."""

    target: np.ndarray
    events: tuple[SafetyEvent, ...]

    @property
    def held(self) -> bool:
        """True when the request was rejected and the previous safe target held."""
        return any(e.kind.startswith("rejected") for e in self.events)


class SafetyOperator:
    """S_task between the policy and the controller; its output is the only target the controller takes.

    Per step, in order: reject (wrong length or any NaN/Inf: the previous safe target holds);
    canonicalise the rotation (rotation vector, angle in [0, pi], ties at pi resolved toward the
    previous target's hemisphere); clip the position to the workspace box; gate spatially; limit the
    translation and the rotation relative to the previous safe target; clip the gripper to [0, 1].
    Before the first target after reset() the reference is the measured state, clipped into the box.

    Gate rule (keep-out box K above the chassis; free-space sub-goals only, contact-critical
    sub-goals — align, place, push, press — pass it freely): a free-space target whose xy lies over
    K's footprint is raised to K's top. A step that starts inside K moves vertically up only (a part
    leaves a slot along its axis before any lateral motion); a step that would enter K from above is
    held on K's top; one that would enter K from the side climbs vertically first. So free-space
    motion never enters K, and goes over the chassis, never through it.

    Args:
        config: the task's limits.
    """

    def __init__(self, config: SafetyConfig) -> None:
        self.config = config
        self._box_min = np.asarray(config.workspace_min, dtype=float)
        self._box_max = np.asarray(config.workspace_max, dtype=float)
        self._keep_min = None if config.keep_out_min is None else np.asarray(config.keep_out_min, dtype=float)
        self._keep_max = None if config.keep_out_max is None else np.asarray(config.keep_out_max, dtype=float)
        self._previous: np.ndarray | None = None  # the last safe target (7,)

    @property
    def previous_target(self) -> np.ndarray | None:
        """(7,) the last safe target, None after reset()."""
        return None if self._previous is None else self._previous.copy()

    def reset(self) -> None:
        """Clear the reference: the next step starts from the measured state, nothing stale is followed."""
        self._previous = None

    def step(self, target: np.ndarray, current_state: np.ndarray, contact_critical: bool = False) -> SafetyOutput:
        """Make one requested target safe.

        Args:
            target: (7,) [x y z rx ry rz gripper] requested (m, rad rotation vector in base, opening [0, 1]).
            current_state: (7,) the measured TCP pose and gripper opening, same layout; the reference
                before the first safe target after reset().
            contact_critical: the current sub-goal is contact-critical (opens the spatial gate).

        Returns:
            the applied target and one SafetyEvent per intervention.
        """
        events: list[SafetyEvent] = []
        if self._previous is None:
            self._previous = self._reference_from(current_state, events)
        requested = np.asarray(target, dtype=float).reshape(-1)
        if requested.shape != (TARGET_DIM,):
            events.append(SafetyEvent("rejected_length", "target", float(requested.size), float(TARGET_DIM)))
            return SafetyOutput(self._previous.copy(), tuple(events))
        bad = np.flatnonzero(~np.isfinite(requested))
        if bad.size:
            i = int(bad[0])
            events.append(
                SafetyEvent("rejected_nonfinite", TARGET_COLUMNS[i], float(requested[i]), float(self._previous[i]))
            )
            return SafetyOutput(self._previous.copy(), tuple(events))
        applied = self._make_safe(requested, contact_critical, events)
        self._previous = applied
        return SafetyOutput(applied.copy(), tuple(events))

    def _reference_from(self, current_state: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        state = np.asarray(current_state, dtype=float).reshape(-1)
        if state.shape != (TARGET_DIM,) or not np.all(np.isfinite(state)):
            raise ValueError(f"SafetyOperator.step current_state must be 7 finite numbers, got {state}")
        reference = state.copy()
        reference[:3] = self._clip_to_box(state[:3], events)
        reference[3:6] = canonical_rotation_vector(pin.exp3(state[3:6]))
        reference[6] = float(np.clip(state[6], 0.0, 1.0))
        return reference

    def _make_safe(self, requested: np.ndarray, contact_critical: bool, events: list[SafetyEvent]) -> np.ndarray:
        previous = self._previous
        applied = np.empty(TARGET_DIM)
        rotation = self._canonicalise(requested[3:6], previous[3:6], events)
        position = self._clip_to_box(requested[:3], events)
        gate = self.config.gated and not contact_critical
        if gate:
            position = self._raise_over_keep_out(position, events)
        step = self._limit_translation(previous[:3], position, events)
        applied[:3] = self._gate_step(previous[:3], step, position, events) if gate else step
        applied[3:6] = self._limit_rotation(previous[3:6], rotation, events)
        applied[6] = self._clip_gripper(requested[6], events)
        return applied

    def _canonicalise(self, rotvec: np.ndarray, reference: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        canonical = canonical_rotation_vector(pin.exp3(rotvec), reference)
        # an event when the request was not canonical (angle > pi); choosing the hemisphere of a
        # half-turn (the down-pointing tool sits there) rewrites the vector, not the rotation
        if np.linalg.norm(rotvec) > np.pi + 1e-9:
            events.append(SafetyEvent("rotation_canonicalised", "rotation",
                                      float(np.linalg.norm(rotvec)), float(np.linalg.norm(canonical))))
        return canonical

    def _clip_to_box(self, position: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        clipped = np.clip(position, self._box_min, self._box_max)
        for i in np.flatnonzero(clipped != position):
            events.append(SafetyEvent("workspace_clip", TARGET_COLUMNS[i], float(position[i]), float(clipped[i])))
        return clipped

    def _over_footprint(self, position: np.ndarray) -> bool:
        return bool(np.all(position[:2] >= self._keep_min[:2]) and np.all(position[:2] <= self._keep_max[:2]))

    def _inside_keep_out(self, position: np.ndarray) -> bool:
        return self._over_footprint(position) and self._keep_min[2] <= position[2] < self._keep_max[2]

    def _raise_over_keep_out(self, position: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        top = self._keep_max[2]
        if not self._over_footprint(position) or position[2] >= top:
            return position
        events.append(SafetyEvent("spatial_gate", "z", float(position[2]), float(top)))
        return np.array([position[0], position[1], top])

    def _gate_step(self, previous: np.ndarray, step: np.ndarray, goal: np.ndarray,
                   events: list[SafetyEvent]) -> np.ndarray:
        """Apply the keep-out rule to the rate-limited ``step`` from ``previous`` toward ``goal`` (3,) m."""
        top = self._keep_max[2]
        if not self._inside_keep_out(previous) and not self._inside_keep_out(step):
            return step
        if not self._inside_keep_out(previous) and previous[2] >= top:
            events.append(SafetyEvent("spatial_gate", "z", float(step[2]), float(top)))
            return np.array([step[0], step[1], top])
        climb_to = min(previous[2] + self.config.max_step_translation, max(goal[2], top))  # exactly top once there
        vertical = np.array([previous[0], previous[1], max(previous[2], climb_to)])
        events.append(SafetyEvent("spatial_gate", "xy", float(np.linalg.norm(step[:2] - previous[:2])), 0.0))
        return vertical

    def _limit_translation(self, previous: np.ndarray, position: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        delta = position - previous
        distance = float(np.linalg.norm(delta))
        limit = self.config.max_step_translation
        if distance <= limit:
            return position
        events.append(SafetyEvent("translation_limit", "xyz", distance, limit))
        return previous + delta * (limit / distance)

    def _limit_rotation(self, previous: np.ndarray, rotvec: np.ndarray, events: list[SafetyEvent]) -> np.ndarray:
        previous_rotation = pin.exp3(previous)
        relative = pin.log3(previous_rotation.T @ pin.exp3(rotvec))
        angle = float(np.linalg.norm(relative))
        limit = self.config.max_step_rotation
        if angle <= limit:
            return rotvec
        events.append(SafetyEvent("rotation_limit", "rotation", angle, limit))
        limited = previous_rotation @ pin.exp3(relative * (limit / angle))
        return canonical_rotation_vector(limited, previous)

    def _clip_gripper(self, gripper: float, events: list[SafetyEvent]) -> float:
        clipped = min(max(float(gripper), 0.0), 1.0)
        if clipped != gripper:
            events.append(SafetyEvent("gripper_clip", "gripper", float(gripper), clipped))
        return clipped
