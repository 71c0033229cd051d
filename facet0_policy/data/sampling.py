"""An episode cut onto the 15 Hz data timeline (:class:`Timeline`, per-tick arrays) and one sample read out of it
(:func:`sample_window`): the pairing rule, the masks and the skew rejection.

Ticks are the whole multiples of the row period from the trial's start event to its stop. Per tick:
the action is the latest ``/safety/target`` applied (bag log time) at or before the tick, masked when
none was yet or when a ``/demo/perturbation`` window covers the time it was applied; the wrench is
the ``/ft/wrench`` sample at or before the tick (header stamp), masked beyond the max gap
(:class:`~facet0_policy.interface.WrenchRing`, as the ROS assembler samples it); the state, the
frames and the labels are the latest at or before the tick. A sample at tick t reads the history
W[t-K+1..t] and the target rows k = 0..H-1 ``[action(t+k) | wrench(t+k+1)]``; rows past the last
tick are masked (the action padded with the last one, the wrench with 0). A tick whose latest frame,
state or wrench is older than its tolerance is rejected, never interpolated.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from facet0_policy.data.bag import Episode, EpisodeError, Stream
from facet0_policy.data.config import ACTION_TARGETS, SampleConfig
from facet0_policy.interface import WrenchRing
from facet0_sim.tasks import TASKS

DONE_INSTRUCTION = "done"  # the next instruction once the last sub-goal is in force
REJECTION_REASONS = ("image_skew", "state_skew", "wrench_skew", "no_label")  # no_label: no chunk label at the tick
_TICK_EPS = 1e-9  # as facet0_policy.interface.data_ticks: an instant on a tick (up to float error) counts it


@dataclass(frozen=True, eq=False)
class Timeline:
    """One episode on the data timeline: T ticks ``first_tick .. first_tick + T - 1`` (tick n at n / rate_hz).

    Args:
        first_tick: n of the first tick; rate_hz: Hz; history_length: K.
        action: (T, 7) executed target in force at each tick (absolute: m, rad, opening fraction).
        action_valid: (T,) a target was in force and not perturbed.
        action_time_s: (T,) s, when that target was applied (NaN if none).
        wrench: (T + K - 1, 6) N, N·m at ticks first_tick - K + 1 .. last (0 where invalid).
        wrench_valid: (T + K - 1,) a sample no older than the max gap.
        state: (T, 7) kinematic state [x y z, rx ry rz, opening] (0 where no pose or gripper state yet).
        frame_index: view -> (T,) the latest frame at or before each tick (-1 if none).
        subgoal_index: (T,) the sub-goal in force (-1 before the first).
        phase_id: (T,) index into ``phases`` of the judge's contact phase (-1 before the first verdict).
        contact: (T,) the judge's contact flag.
        phases: the phase names the episode's verdicts used.
        accepted: (N,) tick indices (0..T-1) of the samples kept.
        rejected: reason -> ticks rejected for it (each tick under its first failing reason).
        plan: (T, H, 7) float32, each tick's own chunk of absolute targets from a label source (NaN where it has
            none; :mod:`facet0_policy.data.labels`), or None where the labels are the executed targets.
        scene: (T, SCENE_WIDTH) float32, the privileged scene features at each tick
            (:func:`facet0_policy.data.privileged.tick_scene`; NaN before the first view), or None for a bag
            without ``/sim/expert_view``.
    """

    first_tick: int
    rate_hz: float
    history_length: int
    action: np.ndarray
    action_valid: np.ndarray
    action_time_s: np.ndarray
    wrench: np.ndarray
    wrench_valid: np.ndarray
    state: np.ndarray
    frame_index: Mapping[str, np.ndarray]
    subgoal_index: np.ndarray
    phase_id: np.ndarray
    contact: np.ndarray
    phases: tuple[str, ...]
    accepted: np.ndarray
    rejected: Mapping[str, int] = field(default_factory=dict)
    plan: np.ndarray | None = None
    scene: np.ndarray | None = None

    @property
    def ticks(self) -> int:
        return int(self.action.shape[0])

    def tick_time(self, index: int | np.ndarray) -> float | np.ndarray:
        """s, the time of tick ``index`` (0..T-1)."""
        return (self.first_tick + np.asarray(index)) / self.rate_hz


def latest_at(stamps_s: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """Index of the latest stamp at or before each time (-1 if none): never a later one. A stamp on the time up to
    float error counts (a header stamp of 0.6 s reads back as 0.6000000000000001, tick 9 at 15 Hz is 0.6)."""
    return np.searchsorted(stamps_s, np.asarray(times_s) + _TICK_EPS, side="right") - 1


def _ages(stamps_s: np.ndarray, index: np.ndarray, times_s: np.ndarray) -> np.ndarray:
    """s since the chosen stamp (inf where there is none)."""
    return np.where(index >= 0, times_s - stamps_s[np.maximum(index, 0)] if stamps_s.size else np.inf, np.inf)


def tick_range(start_s: float, stop_s: float, rate_hz: float) -> tuple[int, int]:
    """(first, last) tick n with start_s <= n / rate_hz <= stop_s (up to the tick epsilon)."""
    return math.ceil(start_s * rate_hz - _TICK_EPS), math.floor(stop_s * rate_hz + _TICK_EPS)


def _actions(episode: Episode, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(action, valid, applied at) per tick: the latest target applied at or before it, perturbed ones masked."""
    targets = episode.targets
    index = latest_at(targets.stamps_s, times)
    found = index >= 0
    chosen = np.maximum(index, 0)
    applied = np.where(found, targets.stamps_s[chosen], np.nan)
    perturbed = np.zeros(times.shape, bool)
    for window in episode.perturbations:
        perturbed |= found & window.covers(applied)
    return np.where(found[:, None], targets.values[chosen], 0.0), found & ~perturbed, applied


def _wrench(wrench: Stream, times: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The history sampling of the ROS assembler: a ring holding every sample, resampled at the ticks."""
    ring = WrenchRing(max(2, len(wrench.stamps_s)))
    for stamp, row in zip(wrench.stamps_s, wrench.values):
        ring.append(float(stamp), row)
    return ring.resample(times, max_gap_s)


def _state(episode: Episode, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((T, 7) state, (T,) s age of its older part: pose or gripper)."""
    pose, grip = latest_at(episode.state.stamps_s, times), latest_at(episode.gripper.stamps_s, times)
    age = np.maximum(_ages(episode.state.stamps_s, pose, times), _ages(episode.gripper.stamps_s, grip, times))
    found = (pose >= 0) & (grip >= 0)
    state = np.concatenate([episode.state.values[np.maximum(pose, 0)],
                            episode.gripper.values[np.maximum(grip, 0)]], axis=1)
    return np.where(found[:, None], state, 0.0), age


def _rejections(episode: Episode, config: SampleConfig, times: np.ndarray, frame_index: Mapping[str, np.ndarray],
                state_age: np.ndarray) -> tuple[np.ndarray, dict[str, int]]:
    """(accepted tick indices, reason -> count): each tick is counted under its first failing channel."""
    image_age = np.max([_ages(episode.frames[v].stamps_s, frame_index[v], times) for v in config.views], axis=0)
    finite = np.all(np.isfinite(episode.wrench.values), axis=1)
    wrench_stamps = episode.wrench.stamps_s[finite]
    wrench_age = _ages(wrench_stamps, latest_at(wrench_stamps, times), times)
    failing = (image_age > config.image_tolerance_s, state_age > config.state_tolerance_s,
               wrench_age > config.wrench_tolerance_s)
    rejected, taken = {}, np.zeros(times.shape, bool)
    for reason, fails in zip(REJECTION_REASONS[:3], failing):
        rejected[reason] = int(np.count_nonzero(fails & ~taken))
        taken |= fails
    return np.flatnonzero(~taken), rejected


def _labels(episode: Episode, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """(sub-goal index, phase id, contact, phases) per tick: the latest message logged at or before it."""
    marks = np.array([m.time_s for m in episode.subgoals], dtype=np.float64)
    goal = latest_at(marks, times)
    subgoal = np.where(goal >= 0, np.array([m.index for m in episode.subgoals] or [0])[np.maximum(goal, 0)], -1)
    phases = tuple(dict.fromkeys(episode.judge_phase))
    verdict = latest_at(episode.judge_s, times)
    ids = np.array([phases.index(p) for p in episode.judge_phase] or [0])
    phase = np.where(verdict >= 0, ids[np.maximum(verdict, 0)], -1)
    contact = np.where(verdict >= 0, np.append(episode.judge_contact, False)[np.maximum(verdict, 0)], False)
    return subgoal.astype(np.int64), phase.astype(np.int64), contact.astype(bool), phases


def cut_episode(episode: Episode, config: SampleConfig) -> Timeline:
    """The episode on the data timeline with its accepted ticks (ValueError if the trial spans no tick).

    Args:
        episode: what the bag recorded.
        config: history, horizon, max gap and skew tolerances.
    """
    first, last = tick_range(episode.start_s, episode.stop_s, config.data_rate_hz)
    if last < first:
        raise EpisodeError(f"{episode.name}: the trial [{episode.start_s}, {episode.stop_s}] s spans no data tick")
    k = config.history_length
    times = np.arange(first, last + 1, dtype=np.float64) / config.data_rate_hz
    action, action_valid, applied = _actions(episode, times)
    wrench_times = np.arange(first - k + 1, last + 1, dtype=np.float64) / config.data_rate_hz
    wrench, wrench_valid = _wrench(episode.wrench, wrench_times, config.wrench_max_gap_s)
    state, state_age = _state(episode, times)
    frames = {v: latest_at(episode.frames[v].stamps_s, times) for v in config.views}
    accepted, rejected = _rejections(episode, config, times, frames, state_age)
    subgoal, phase, contact, phases = _labels(episode, times)
    return Timeline(first, config.data_rate_hz, k, action, action_valid, applied, wrench, wrench_valid, state,
                    frames, subgoal, phase, contact, phases, accepted, rejected)


def subgoal_chain(episode: Episode) -> tuple[tuple[str, str], ...]:
    """(verb, instruction) of each sub-goal by index: as the bag announced them, the task's spec for the rest."""
    spec = TASKS.get(episode.task).subgoals if episode.task in TASKS else ()
    chain = {i: (g.verb, g.instruction) for i, g in enumerate(spec)}
    chain.update({m.index: (m.verb, m.instruction) for m in episode.subgoals})
    return tuple(chain[i] for i in range(max(chain) + 1) if i in chain) if chain else ()


def next_instruction(chain: tuple[tuple[str, str], ...], index: int) -> str:
    """The instruction after sub-goal ``index`` (the first one before any; DONE_INSTRUCTION after the last)."""
    return chain[index + 1][1] if index + 1 < len(chain) else DONE_INSTRUCTION




def _planned(timeline: Timeline, tick: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """((horizon, 7) the tick's chunk label, (horizon,) its finite rows)."""
    if timeline.plan is None:
        raise ValueError("action_target = 'planned' needs chunk labels: build the dataset with a label source "
                         "(facet0 dataset build --labels plan)")
    if horizon > timeline.plan.shape[1]:
        raise ValueError(f"horizon = {horizon} rows, the chunk labels have {timeline.plan.shape[1]}")
    action = timeline.plan[tick, :horizon].astype(np.float64)
    valid = np.all(np.isfinite(action), axis=1)
    return np.where(valid[:, None], action, 0.0), valid


def with_chunk_labels(timeline: Timeline, plan: np.ndarray | None, scene: np.ndarray | None) -> Timeline:
    """The timeline with its chunk labels and scene features; with labels, an accepted tick without one (no view
    yet: before the first) is rejected as ``no_label``."""
    if plan is None:
        return dataclasses.replace(timeline, scene=scene)
    labelled = np.all(np.isfinite(plan[timeline.accepted, 0]), axis=1)
    rejected = {**timeline.rejected, "no_label": int(np.count_nonzero(~labelled))}
    return dataclasses.replace(timeline, plan=plan, scene=scene, accepted=timeline.accepted[labelled],
                               rejected=rejected)


def sample_window(timeline: Timeline, tick: int, horizon: int, action_target: str = "commanded"
                  ) -> dict[str, np.ndarray]:
    """The arrays of the sample at tick index ``tick`` (0..T-1).

    Args:
        action_target: "commanded": row k's pose is the target in force at tick t+k; "reached": the TCP pose
            measured at tick t+k+1, the pose that target led to (the gripper column stays the command).
            The commanded target of the scripted expert runs up to ~0.17 m ahead of the arm in free space
            (the controller caps the speed), a lead nothing in the observation shows; the reached pose
            carries no such hidden state. "planned": row k is row k of the tick's own chunk label
            (``timeline.plan``, e.g. the expert's plan for the state at t), masked where it is NaN;
            ValueError for a timeline without one or a horizon longer than its chunks.

    Returns:
        state (7,); wrench_history (K, 6) N, N·m at ticks t-K+1..t and wrench_history_mask (K,);
        target (H, 13) rows ``[action(t+k) | wrench(t+k+1)]``; action_mask (H,) and wrench_mask (H,),
        False past the episode's last tick, for perturbed or absent actions and for missing wrenches.
    """
    k, count = timeline.history_length, timeline.ticks
    rows = np.arange(tick, tick + horizon)
    action_rows = np.minimum(rows, count - 1)
    wrench_ticks = rows + 1
    inside = wrench_ticks < count
    wrench_rows = np.minimum(wrench_ticks, count - 1) + k - 1
    action = timeline.action[action_rows]
    action_mask = (rows < count) & timeline.action_valid[action_rows]
    if action_target == "planned":
        action, action_mask = _planned(timeline, tick, horizon)
    elif action_target == "reached":
        action = np.concatenate([timeline.state[np.minimum(rows + 1, count - 1), :6], action[:, 6:]], axis=1)
        action_mask &= rows + 1 < count
    elif action_target != "commanded":
        raise ValueError(f"action_target = {action_target!r}, allowed {ACTION_TARGETS}")
    target = np.concatenate([action, np.where(inside[:, None], timeline.wrench[wrench_rows], 0.0)], axis=1)
    return {
        "state": timeline.state[tick].copy(),
        "wrench_history": timeline.wrench[tick: tick + k].copy(),
        "wrench_history_mask": timeline.wrench_valid[tick: tick + k].copy(),
        "target": target,
        "action_mask": action_mask,
        "wrench_mask": inside & timeline.wrench_valid[wrench_rows],
    }
