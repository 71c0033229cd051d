"""Rollouts with interventions: the supervisor takes over when a policy rollout leaves a sub-goal's envelope.

The scripted expert stands in for the person watching a rollout. It decides on every decision (through the
:class:`~facet0_ros.demos.takeover.TakeoverBackend` switch, as in a takeover episode) and takes over when the
rollout leaves the envelope of the sub-goal in force:

- ``stalled``: the sub-goal has been in force longer than its budget (``stall_s``, per verb);
- ``off_axis_force``: the wrist force across the task frame's z axis (the motion axis) is above a fraction of
  the sub-goal's F_max (the sensor frame is the TCP's orientation: both sites sit in the hand body);
- ``lateral_error``: in a contact-critical sub-goal, the part is at its seat's entrance and off its axis by
  more than the chamfer, from the privileged view (the part's pose against its installed pose, in the slot
  frame).

With a ``grace_s`` it waits that long after it first sees a breach: a policy that is back inside the envelope
(or has completed the sub-goal) by then recovered on its own, and the supervisor does not take over. Every
breach it saw is a :class:`Detection` (recovered or not): the paper's recovery rate is the share recovered.

It hands back once the sub-goal in force has advanced (it completed it), or, for a force or lateral breach,
once it has driven ``recover_s`` and the envelope holds again. Each segment is an
:class:`~msg_schemas.wire.Intervention` on ``/demo/intervention``; whether its sub-goal was completed is
recorded after the trial (the paper's success filter, in the episode's ``episode.json``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from facet0_policy.fields import check_range, load_yaml_config
from facet0_policy.interface import PolicyObservation, exp3
from facet0_sim.tasks.spec import TaskSpec
from msg_schemas.share import params_dir as shipped_params_dir
from msg_schemas.wire import Intervention

INTERVENTION_FILE = Path("rollouts") / "intervention.yaml"


@dataclass(frozen=True)
class InterventionConfig:
    """The envelope of a sub-goal, and when the supervisor hands back (``params/rollouts/intervention.yaml``).

    Args:
        stall_s: s per sub-goal verb before a rollout counts as stalled, [0.5, 600].
        off_axis_fraction: the off-axis force that breaks the envelope, as a fraction of F_max, [0.05, 1].
        lateral_error_m: m, the part's offset from its seat's axis that breaks it near the entrance, [1e-4, 0.01].
        near_entrance_m: m, how far above its seat's entrance the lateral check starts, [0, 0.05] ...
        near_axis_m: m, ... within this of its axis (an attempted insertion; farther is still the approach),
            [1e-3, 0.1]. The check runs in the contact-critical sub-goals (align, place, push, press).
        recover_s: s the supervisor drives at least after a force or lateral breach, [0, 30].
        grace_s: s between seeing a breach and taking over, [0, 30] (0: at once; the rollouts that train a
            critic take over at once, a supervised evaluation gives the policy a chance to recover).
    """

    stall_s: Mapping[str, float] = field(default_factory=dict)
    off_axis_fraction: float = 0.5
    lateral_error_m: float = 0.0015
    near_entrance_m: float = 0.003
    near_axis_m: float = 0.02
    recover_s: float = 1.0
    grace_s: float = 0.0

    def __post_init__(self) -> None:
        for verb, budget in self.stall_s.items():
            check_range("InterventionConfig", f"stall_s[{verb!r}]", budget, 0.5, 600.0)
        for name, low, high in (("off_axis_fraction", 0.05, 1.0), ("lateral_error_m", 1e-4, 0.01),
                                ("near_entrance_m", 0.0, 0.05), ("near_axis_m", 1e-3, 0.1), ("recover_s", 0.0, 30.0),
                                ("grace_s", 0.0, 30.0)):
            check_range("InterventionConfig", name, getattr(self, name), low, high)

    def stall_budget(self, verb: str) -> float:
        if verb not in self.stall_s:
            raise KeyError(f"InterventionConfig.stall_s has no budget for {verb!r}; it has {sorted(self.stall_s)}")
        return float(self.stall_s[verb])

    @classmethod
    def load(cls, path: Path | None = None) -> InterventionConfig:
        """The config in ``path`` (default: the shipped ``params/rollouts/intervention.yaml``)."""
        return load_yaml_config(cls, path or config_path(""))


def config_path(params_dir: str) -> Path:
    """``rollouts/intervention.yaml`` of the params folder ``params_dir`` ("": the shipped ``params/``)."""
    return (Path(params_dir) if params_dir else shipped_params_dir()) / INTERVENTION_FILE


def off_axis_force(observation: PolicyObservation) -> float:
    """N, the latest valid wrist force across the task frame's z axis (0 without a sample)."""
    valid = np.flatnonzero(observation.wrench_mask)
    if not len(valid):
        return 0.0
    force_tcp = observation.wrench_history[valid[-1], :3]
    force_task = observation.task_rotation.T @ (exp3(observation.kinematic_state[3:6]) @ force_tcp)
    return float(np.hypot(force_task[0], force_task[1]))


def lateral_error_near_entrance(view: Any, config: InterventionConfig) -> float:
    """m, the part's offset from its seat's axis where it is held at the entrance: within ``near_entrance_m``
    above it and ``near_axis_m`` of the axis (0 elsewhere). ``view``: the privileged
    ``facet0_sim.expert.ExpertObservation``."""
    if view is None or not view.part_held:
        return 0.0
    slot_position, slot_rotation = view.slot_frame
    goal_position = np.asarray(view.part_goal_pose[0])
    offset = slot_rotation.T @ (np.asarray(view.part_pose[0]) - goal_position)  # slot z points into the slot
    seat_depth = float(slot_rotation[:, 2] @ (goal_position - np.asarray(slot_position)))
    lateral, above_entrance = float(np.hypot(offset[0], offset[1])), -offset[2] - seat_depth
    return lateral if above_entrance <= config.near_entrance_m and lateral <= config.near_axis_m else 0.0


def breach(observation: PolicyObservation, config: InterventionConfig, time_in_subgoal_s: float) -> str | None:
    """The envelope the observation is outside of (an INTERVENTION_REASONS entry), or None."""
    goal = observation.subgoal
    if goal is None:
        return None
    if time_in_subgoal_s > config.stall_budget(goal.verb):
        return "stalled"
    if off_axis_force(observation) > config.off_axis_fraction * goal.f_max:
        return "off_axis_force"
    if goal.contact_critical and lateral_error_near_entrance(observation.privileged, config) > config.lateral_error_m:
        return "lateral_error"
    return None


@dataclass(frozen=True)
class Detection:
    """A breach of the envelope the supervisor saw: when, in which sub-goal, why, and whether the policy was back
    inside it (or past the sub-goal) within the grace window, without a takeover."""

    time_s: float
    subgoal_index: int
    reason: str
    recovered: bool


class InterventionSupervisor:
    """Decides, on every decision of both slots, whether the learned policy or the supervisor drives.

    Args:
        spec: the task (the verbs of its chain).
        config: the envelope and the hand-back rule.
    """

    def __init__(self, spec: TaskSpec, config: InterventionConfig | None = None) -> None:
        self.spec, self.config = spec, config or InterventionConfig.load()
        self.marks: list[Intervention] = []
        self.reset(0)

    def reset(self, seed: int) -> None:
        """A new trial (``seed``: the loop's ChunkPerturbation signature; the supervisor draws nothing)."""
        self.marks, self._pending = [], []
        self.detections: list[Detection] = []
        self._subgoal, self._since = -1, 0.0
        self._active: tuple[float, int, str] | None = None
        self._seen: tuple[float, int, str] | None = None  # a breach within its grace window

    def learned_drives_at(self, observation: PolicyObservation) -> bool:
        now, index = observation.time_s, observation.subgoal_index
        if index != self._subgoal:
            if self._active is not None:
                self._hand_back(now)  # the supervisor completed the sub-goal
            self._resolve(recovered=True)  # the policy completed it within the grace window
            self._subgoal, self._since = index, now
        reason = breach(observation, self.config, now - self._since)
        if self._active is None:
            if reason is None:
                self._resolve(recovered=True)
            elif 0 <= index < len(self.spec.subgoals):
                self._seen = self._seen or (now, index, reason)
                if now - self._seen[0] >= self.config.grace_s:
                    self._active = (now, index, self._seen[2])
                    self._resolve(recovered=False)
            return self._active is None
        start, _, cause = self._active
        if cause != "stalled" and now - start >= self.config.recover_s and reason is None:
            self._hand_back(now)
            return True
        return False

    def finish(self, now_s: float) -> None:
        """The trial ended: an intervention still running ends now; a breach still in its grace window was not
        recovered."""
        if self._active is not None:
            self._hand_back(now_s)
        self._resolve(recovered=False)

    def _resolve(self, recovered: bool) -> None:
        if self._seen is not None:
            self.detections.append(Detection(*self._seen, recovered=recovered))
            self._seen = None

    def apply(self, chunk: np.ndarray, now_s: float, subgoal_index: int) -> tuple[np.ndarray, Intervention | None]:
        """The chunk unchanged, and the mark of an intervention that ended since the last call (the loop
        publishes it on ``/demo/intervention``)."""
        return chunk, (self._pending.pop(0) if self._pending else None)

    def drain(self) -> list[Intervention]:
        """The marks not published yet (after :meth:`finish`, at the trial's end)."""
        pending, self._pending = self._pending, []
        return pending

    def _hand_back(self, now_s: float) -> None:
        start, index, reason = self._active
        self._active = None
        if now_s > start:
            mark = Intervention(start, now_s, index, self.spec.subgoals[index].verb, reason)
            self.marks.append(mark)
            self._pending.append(mark)
