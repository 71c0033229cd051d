"""Takeover episodes (DAgger-style): a learned policy drives for a window, then the expert takes over.

A policy trained on the expert's own trajectories meets, in closed loop, states the expert never
visited (its own small errors compound), and has never been shown how to come back from them. A
takeover episode shows it: in each selected sub-goal, a random delay after the sub-goal came in
force, a learned policy (both slots: coarse and refinement) drives the arm for a random duration;
then the scripted expert, which kept deciding all along, drives again from wherever the learned
policy left the arm. Each window is announced on ``/demo/perturbation`` as a window with a zero
offset, so the dataset masks the targets the learned policy applied and keeps the expert's
recovery after it (the recovery tier of the mixture), as for the perturbation episodes of
:mod:`facet0_ros.demos.perturbation`.

The switch sits in the backends: :func:`takeover_backends` registers, for each slot, a backend that
runs the expert and the learned one on every decision and returns the learned chunk inside a window
(the expert keeps its own plan current, so it takes over without a stale waypoint).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from facet0_policy.interface import BackendConfig, BackendEntry, BackendRegistry, Policy, PolicyObservation
from facet0_ros.demos.perturbation import select_subgoals
from facet0_sim.tasks.spec import TaskSpec
from msg_schemas.wire import Perturbation

TAKEOVER_COARSE, TAKEOVER_REFINEMENT = "takeover-coarse", "takeover-refinement"
NO_OFFSET = (0.0,) * 6
MARK_MARGIN_S = 0.1  # the mark outlasts the window: the last learned chunk runs until the next refinement decision
DAGGER_SEGMENT_S = 1.0  # s per draw of DecisionMix: ten coarse decisions, one of them drives


@dataclass(frozen=True)
class TakeoverConfig:
    """When the learned policy drives in a takeover episode.

    Args:
        verbs: the sub-goals that may get a window. Not the insertions (place, push): there a policy's slip
            under the clearance jams the part past F_max, and a trial with a violation is not a
            demonstration; they get the bounded offsets of the perturbation episodes instead.
        probability: chance that an eligible sub-goal gets a window, [0, 1] (every episode has one at least).
        delay_s: (min, max) s after the sub-goal came in force before the window opens.
        duration_s: (min, max) s the learned policy drives.
    """

    verbs: tuple[str, ...] = ("pick", "hold", "rotate", "align", "press")
    probability: float = 0.5
    delay_s: tuple[float, float] = (0.0, 1.5)
    duration_s: tuple[float, float] = (1.0, 4.0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.probability <= 1.0:
            raise ValueError(f"TakeoverConfig.probability = {self.probability}, allowed [0, 1]")
        for name, (low, high) in (("delay_s", self.delay_s), ("duration_s", self.duration_s)):
            if not 0.0 <= low <= high <= 20.0:
                raise ValueError(f"TakeoverConfig.{name} = {(low, high)} s, expected 0 <= min <= max <= 20")
        if self.duration_s[0] <= 0.0:
            raise ValueError(f"TakeoverConfig.duration_s = {self.duration_s}: the window must be non-empty")


class TakeoverSchedule:
    """The windows of one takeover episode; the loop's ``ChunkPerturbation`` (it announces each window).

    Args:
        spec: the task (one draw per sub-goal of its chain).
        config: probability and timing.
    """

    def __init__(self, spec: TaskSpec, config: TakeoverConfig | None = None) -> None:
        self.spec = spec
        self.config = config or TakeoverConfig()
        self.marks: list[Perturbation] = []
        self.reset(0)

    def reset(self, seed: int) -> None:
        """A new episode, its windows drawn from ``seed`` (the same seed, the same windows)."""
        rng = np.random.default_rng([seed, 0x7A4E0])
        self._draws = rng.random((len(self.spec.subgoals), 3))
        eligible = np.array([goal.verb in self.config.verbs for goal in self.spec.subgoals])
        self._selected = select_subgoals(self._draws[:, 0], eligible, self.config.probability)
        self._subgoal = -1
        self._window: Perturbation | None = None
        self._announced: Perturbation | None = None
        self.marks = []

    def learned_drives_at(self, observation: PolicyObservation) -> bool:
        """:meth:`learned_drives` at the observation's time and sub-goal (the :class:`TakeoverBackend`'s question)."""
        return self.learned_drives(observation.time_s, observation.subgoal_index)

    def learned_drives(self, now_s: float, subgoal_index: int) -> bool:
        """Whether the learned policy's chunk is the one executed at ``now_s`` (opens a window when one is due)."""
        if subgoal_index != self._subgoal and subgoal_index >= 0:
            self._enter(subgoal_index, now_s)
        window = self._window
        return window is not None and window.start_s <= now_s < window.end_s

    def apply(self, chunk: np.ndarray, now_s: float, subgoal_index: int) -> tuple[np.ndarray, Perturbation | None]:
        """The chunk unchanged, and the window's mark once, at its first executed chunk (from ``now_s`` to the
        window's end plus MARK_MARGIN_S)."""
        window = self._window
        if window is None or window is self._announced or not window.start_s <= now_s < window.end_s:
            return chunk, None
        self._announced = window
        mark = dataclasses.replace(window, start_s=now_s, end_s=window.end_s + MARK_MARGIN_S)
        self.marks.append(mark)
        return chunk, mark

    def _enter(self, index: int, now_s: float) -> None:
        self._subgoal, self._window = index, None
        if index >= len(self.spec.subgoals) or not self._selected[index]:
            return
        draws = self._draws[index]
        low, high = self.config.delay_s
        start = now_s + low + (high - low) * draws[1]
        low, high = self.config.duration_s
        self._window = Perturbation(start, start + low + (high - low) * draws[2], NO_OFFSET, index,
                                    self.spec.subgoals[index].verb)


class DecisionMix:
    """DAgger's mixture (``facet0 dagger``): in each segment of ``segment_s`` the expert's plan is executed with
    probability ``beta``, the learned policy's chunks otherwise; the loop's ``ChunkPerturbation`` too (it offsets
    and marks nothing: every tick of such an episode is labelled with the expert's plan for its state, whoever
    drove).

    The draw is a function of the episode's seed and the segment's index on the coarse grid, so both slots of one
    decision period agree and a seed replays. Segments, not single decisions: drawn per 0.1 s decision, the two
    alternated every decision or two, and where they disagreed (a student's hold 5-10 mm from the expert's) the
    arm never came to rest: 12 of 48 RAM and Disk episodes of a round stalled in a hold, which needs a steady pose.

    Args:
        beta: the expert's share of the segments, [0, 1].
        decision_period_s: s between coarse decisions (1 / the coarse node's rate_hz).
        segment_s: s of one draw, a whole number of decisions (at least one).
    """

    def __init__(self, beta: float, decision_period_s: float, segment_s: float = DAGGER_SEGMENT_S) -> None:
        if not 0.0 <= beta <= 1.0:
            raise ValueError(f"DecisionMix.beta = {beta}, allowed [0, 1]")
        if not decision_period_s > 0.0:
            raise ValueError(f"DecisionMix.decision_period_s = {decision_period_s} s, expected > 0")
        if not segment_s > 0.0:
            raise ValueError(f"DecisionMix.segment_s = {segment_s} s, expected > 0")
        self.beta, self.decision_period_s = beta, decision_period_s
        self.decisions_per_segment = max(1, round(segment_s / decision_period_s))
        self.marks: list[Perturbation] = []
        self.reset(0)

    def reset(self, seed: int) -> None:
        self._seed, self.marks = seed, []

    def learned_drives_at(self, observation: PolicyObservation) -> bool:
        decision = int(np.floor(observation.time_s / self.decision_period_s + 1e-6))
        segment = decision // self.decisions_per_segment
        return float(np.random.default_rng([self._seed, segment, 0xDA6]).random()) >= self.beta

    def apply(self, chunk: np.ndarray, now_s: float, subgoal_index: int) -> tuple[np.ndarray, Perturbation | None]:
        return chunk, None


class Switch(Protocol):
    """Who drives at an observation: a takeover episode's windows, a rollout's supervisor, DAgger's mixture (both
    slots share one)."""

    def learned_drives_at(self, observation: PolicyObservation) -> bool: ...


class TakeoverBackend:
    """One slot's switch between the expert and a learned backend: the expert decides every time (its plan stays
    current, so it takes over without a stale waypoint); the learned chunk is returned where ``switch`` says so.

    Args:
        expert: the scripted backend (reads the privileged view).
        learned: the learned backend (its observation carries no privileged view).
        switch: the episode's windows (:class:`TakeoverSchedule`) or supervisor
            (:class:`facet0_ros.demos.intervention.InterventionSupervisor`), shared by both slots.
    """

    def __init__(self, expert: Policy, learned: Policy, switch: Switch) -> None:
        self.expert, self.learned, self.switch = expert, learned, switch

    def reset(self) -> None:
        self.expert.reset()
        self.learned.reset()

    def infer(self, observation: PolicyObservation) -> np.ndarray:
        chunk = self.expert.infer(observation)
        if self.switch.learned_drives_at(observation):
            return self.learned.infer(dataclasses.replace(observation, privileged=None))
        return chunk


def takeover_backends(registry: BackendRegistry, policy: Any, schedule: Switch) -> BackendRegistry:
    """A registry with :data:`TAKEOVER_COARSE` and :data:`TAKEOVER_REFINEMENT`: the expert switched with the
    slots of ``policy`` (a ``ResolvedPolicy``: its backends and checkpoints) by ``schedule``."""
    takeover = BackendRegistry(entry_points=[])

    def entry(expert: str, learned: str, checkpoint: str) -> BackendEntry:
        def make(config: BackendConfig) -> TakeoverBackend:
            return TakeoverBackend(registry.make(expert, config),
                                   registry.make(learned, dataclasses.replace(config, checkpoint=checkpoint)),
                                   schedule)
        return BackendEntry(make, privileged=True, views=registry.get(learned).views,
                            description=f"{expert}, switched with {learned} (takeover windows or interventions)")

    takeover.register(TAKEOVER_COARSE, entry("scripted", policy.coarse_backend, policy.coarse_checkpoint))
    takeover.register(TAKEOVER_REFINEMENT, entry("scripted", policy.refinement_backend,
                                                 policy.refinement_checkpoint))
    return takeover


def switched_params(task: str, params: Any, policy: Any, schedule: Switch) -> tuple[Any, BackendRegistry]:
    """The cell's ``params`` (a ``CellParams``) and backends for ``task`` with the expert switched with ``policy``'s
    slots by ``schedule`` (takeover windows, DAgger's mixture, a supervisor): both slots run the takeover backends,
    the learned checkpoints in their registry entries."""
    from facet0_policy.interface import default_backends  # noqa: PLC0415 (the entry points: only in a loop's process)

    params = dataclasses.replace(params, **{node: dataclasses.replace(getattr(params, node), checkpoint="")
                                            for node in ("coarse_policy", "refinement_expert")})
    params = params.for_task(task, coarse_policy=TAKEOVER_COARSE, refinement_expert=TAKEOVER_REFINEMENT)
    return params, takeover_backends(default_backends(), policy, schedule)
