"""A recorded rollout's judge trace and step rewards, from its bag (``facet0_policy.data.bag.Episode``)."""
from __future__ import annotations

import numpy as np

from facet0_policy.data.bag import Episode
from facet0_policy.refine.reward import JudgeTrace, RewardConfig, step_rewards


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
