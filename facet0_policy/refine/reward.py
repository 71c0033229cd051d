"""The per-step reward of value-guided refinement (the paper's Eq. reward, "Interaction Valuation").

    r_t = Omega_t (1 + beta [1 - dt / T_max]_+) - alpha [||w_t||_phi - 1]_+

Omega_t is 1 on the step a sub-goal completes (the judge's verdict turns complete), dt the time spent in that
sub-goal, T_max its budget (per verb, ``params/refine/reward.yaml``), and ||w_t||_phi the contact force over the
limit of the sub-goal in force, so that any value above 1 is a violation. The cell's judge gives one envelope per
sub-goal (its ``f_max`` on the force magnitude: what ``/task/judge`` calls ``wrench_norm`` and ``violation``),
not one per axis and phase; the normalised wrench here is that ratio.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import numpy as np

from facet0_policy.fields import check_range, load_yaml_config


@dataclass(frozen=True)
class RewardConfig:
    """The exchange rates of the reward and the sub-goals' time budgets.

    Args:
        alpha: reward lost per unit of normalised force above the limit, per step, [0, 100].
        beta: bonus for completing a sub-goal at once (falling linearly to 0 at T_max), [0, 10].
        t_max_s: s, the time budget of each sub-goal verb, [0.01, 600].
    """

    alpha: float = 1.0
    beta: float = 0.5
    t_max_s: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_range("RewardConfig", "alpha", self.alpha, 0.0, 100.0)
        check_range("RewardConfig", "beta", self.beta, 0.0, 10.0)
        for verb, budget in self.t_max_s.items():
            check_range("RewardConfig", f"t_max_s[{verb!r}]", budget, 0.01, 600.0)

    def budget(self, verb: str) -> float:
        """T_max of ``verb`` in s; a KeyError naming the verbs the config has."""
        if verb not in self.t_max_s:
            raise KeyError(f"RewardConfig.t_max_s has no budget for sub-goal {verb!r}; it has {sorted(self.t_max_s)}")
        return float(self.t_max_s[verb])

    @classmethod
    def load(cls, path: Path) -> RewardConfig:
        """The config in the YAML file ``path`` (``params/refine/reward.yaml``)."""
        return load_yaml_config(cls, path)


@dataclass(frozen=True)
class JudgeTrace:
    """The judge's verdicts of one rollout, one row per step (``/task/judge`` on the rollout's timeline).

    Args:
        time_s: (T,) s since the trial's start, increasing.
        subgoal_index: (T,) the sub-goal in force (== len(verbs) once the chain is done).
        subgoal_complete: (T,) the sub-goal in force is complete.
        normalized_wrench: (T,) contact force / f_max of the sub-goal in force (> 1 is a violation).
        verbs: the chain's sub-goal verbs, in order.
    """

    time_s: np.ndarray
    subgoal_index: np.ndarray
    subgoal_complete: np.ndarray
    normalized_wrench: np.ndarray
    verbs: tuple[str, ...]

    def __post_init__(self) -> None:
        lengths = {len(self.time_s), len(self.subgoal_index), len(self.subgoal_complete), len(self.normalized_wrench)}
        if len(lengths) != 1:
            raise ValueError(f"JudgeTrace: the per-step arrays differ in length ({sorted(lengths)})")
        if np.any(np.diff(self.time_s) < 0):
            raise ValueError("JudgeTrace.time_s must not decrease")
        if not np.all(np.isfinite(self.normalized_wrench)) or np.any(self.normalized_wrench < 0):
            raise ValueError("JudgeTrace.normalized_wrench must be finite and >= 0")

    def completions(self) -> np.ndarray:
        """Omega_t: (T,) True on the first step each sub-goal's verdict reads complete."""
        complete = np.asarray(self.subgoal_complete, bool)
        index = np.asarray(self.subgoal_index)
        before = np.concatenate([[False], complete[:-1]]) & (np.concatenate([[-1], index[:-1]]) == index)
        return complete & ~before & (index < len(self.verbs))

    def time_in_subgoal(self) -> np.ndarray:
        """dt: (T,) s since the sub-goal in force came in force (the first step it was in force)."""
        index = np.asarray(self.subgoal_index)
        starts = np.flatnonzero(np.concatenate([[True], index[1:] != index[:-1]]))
        start_of_step = starts[np.searchsorted(starts, np.arange(len(index)), side="right") - 1]
        return self.time_s - self.time_s[start_of_step]


def step_rewards(trace: JudgeTrace, config: RewardConfig, tick_times_s: np.ndarray | None = None) -> np.ndarray:
    """r_t: (T,) float, on the verdicts' own steps, or on the ticks ``tick_times_s`` (increasing, s).

    On ticks, r_t is what follows the decision at tick t: a verdict counts at the last tick before it (before the
    first tick: at the first; past the last tick: at the last, where the chain's final completion falls as the
    trial stops), so a tick earns every completion up to the next tick, and loses alpha times the worst excess
    force among them, and the reward does not grow with the judge's publication rate.
    """
    omega = trace.completions()
    budgets = np.array([config.budget(trace.verbs[i]) if i < len(trace.verbs) else np.inf
                        for i in np.asarray(trace.subgoal_index)])
    speed = np.clip(1.0 - trace.time_in_subgoal() / budgets, 0.0, None)
    progress = np.where(omega, 1.0 + config.beta * speed, 0.0)
    excess = np.clip(np.asarray(trace.normalized_wrench, float) - 1.0, 0.0, None)
    if tick_times_s is None:
        return progress - config.alpha * excess
    ticks = np.asarray(tick_times_s, float)
    slot = tick_slots(trace, ticks, caused=True)
    earned, worst = np.zeros(len(ticks)), np.zeros(len(ticks))
    np.add.at(earned, slot, progress)
    np.maximum.at(worst, slot, excess)
    return earned - config.alpha * worst


def tick_slots(trace: JudgeTrace, tick_times_s: np.ndarray, caused: bool = False) -> np.ndarray:
    """(steps,) the tick each verdict counts at: the first at or after it, where the state shows it; ``caused``: the
    last before it, whose decision led to it (a verdict in (t, t + 1] is the outcome of tick t's). Clipped to the
    ticks."""
    ticks = np.asarray(tick_times_s, float)
    after = np.searchsorted(ticks, trace.time_s, side="left")
    return np.clip(after - 1 if caused else after, 0, len(ticks) - 1)


def chain_progress(trace: JudgeTrace, tick_times_s: np.ndarray) -> np.ndarray:
    """(T,) the share of the sub-goal chain complete at each tick, in [0, 1] (a completion from the first tick at or
    after it: one tick after step_rewards pays it, to the decision that led to it)."""
    done = np.zeros(len(tick_times_s))
    np.add.at(done, tick_slots(trace, tick_times_s), trace.completions().astype(float))
    return np.cumsum(done) / max(len(trace.verbs), 1)
