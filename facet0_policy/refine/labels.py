"""A recorded rollout's labels on its data timeline, from its bag (``facet0_policy.data.bag.Episode``): the judge
trace, the step rewards, the contact regime and intensity, and which ticks the supervisor drove."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facet0_policy.data.bag import Episode
from facet0_policy.data.sampling import Timeline
from facet0_policy.refine.credit import CreditConfig, contact_intensity
from facet0_policy.refine.reward import JudgeTrace, RewardConfig, chain_progress, step_rewards


def judge_trace(episode: Episode) -> JudgeTrace:
    """The episode's ``/task/judge`` verdicts as a :class:`JudgeTrace` on their log times, the force normalised by
    the ``f_max`` its ``/task/subgoal`` messages gave each sub-goal (0 past the chain)."""
    marks = {m.index: m for m in episode.subgoals}
    verbs = tuple(marks[i].verb for i in sorted(marks))
    if sorted(marks) != list(range(len(verbs))):
        raise ValueError(f"{episode.name}: sub-goal messages for indices {sorted(marks)}, expected 0..{len(verbs) - 1}")
    index = np.array([j.subgoal_index for j in episode.judges], dtype=np.int64)
    limit = np.array([marks[i].f_max if i in marks else np.inf for i in index])
    force = np.array([j.wrench_norm for j in episode.judges], dtype=np.float64)
    return JudgeTrace(np.asarray(episode.judge_s, float), index,
                      np.array([j.subgoal_complete for j in episode.judges], bool), force / limit, verbs)


def episode_rewards(episode: Episode, tick_times_s: np.ndarray, config: RewardConfig) -> np.ndarray:
    """r_t of the episode on the ticks ``tick_times_s`` (log times, s: those of its dataset timeline)."""
    return step_rewards(judge_trace(episode), config, tick_times_s)


@dataclass(frozen=True, eq=False)
class EpisodeLabels:
    """One episode's labels, one row per tick of its timeline.

    Args:
        rewards: (T,) r_t.
        intensity: (T,) c_t in [0, 1] from the wrist wrench (``contact_intensity``).
        in_contact: (T,) the regime rho_t: c_t at or above the config's threshold (the paper's rule; the judge's
            contact flag also counts a part resting on its feeder).
        intervened: (T,) the tick falls in a supervisor's segment (``/demo/intervention``).
        terminal: the trial ended in a terminal state (its chain complete); a timeout is a truncation.
        progress: (T,) the share of the sub-goal chain complete at the tick (the critic's progress head).
    """

    rewards: np.ndarray
    intensity: np.ndarray
    in_contact: np.ndarray
    intervened: np.ndarray
    terminal: bool
    progress: np.ndarray

    @property
    def subgoal_reached(self) -> np.ndarray:
        """(T,) bool: the sub-goal in force at the tick is completed later in the episode (the success ranking's
        label: it tells a frame on the way to a completion from one that stalls, where the whole trial fails)."""
        return self.progress < self.progress[-1] if len(self.progress) else np.zeros(0, bool)

    @property
    def episode_return(self) -> float:
        return float(self.rewards.sum())


def label_episode(episode: Episode, timeline: Timeline, reward: RewardConfig, credit: CreditConfig
                  ) -> EpisodeLabels:
    """The labels of ``episode`` on ``timeline`` (its ``cut_episode``)."""
    ticks = timeline.tick_time(np.arange(timeline.ticks))
    wrench = timeline.wrench[timeline.history_length - 1:]
    intensity = contact_intensity(wrench, credit.intensity_window, credit.intensity_saturation_n)
    intervened = np.zeros(timeline.ticks, bool)
    for segment in episode.interventions:
        intervened |= segment.covers(ticks)
    trace = judge_trace(episode)
    return EpisodeLabels(rewards=step_rewards(trace, reward, ticks), intensity=intensity,
                         in_contact=intensity >= credit.contact_threshold, intervened=intervened,
                         terminal=episode.complete, progress=chain_progress(trace, ticks))
