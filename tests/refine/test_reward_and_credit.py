"""The step reward on hand-made judge traces, and contact-selective credit on synthetic rollouts."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from facet0_policy.refine.credit import CreditConfig, contact_intensity, credit_scores, positive_labels
from facet0_policy.refine.reward import JudgeTrace, RewardConfig, chain_progress, step_rewards
from facet0_sim.tasks import TASKS

REPO = Path(__file__).resolve().parents[2]
CONFIG = RewardConfig(alpha=2.0, beta=0.5, t_max_s={"pick": 4.0, "align": 2.0})


def trace(index, complete, wrench=None, verbs=("pick", "align"), dt=0.5) -> JudgeTrace:
    index = np.asarray(index)
    return JudgeTrace(np.arange(len(index)) * dt, index, np.asarray(complete, bool),
                      np.zeros(len(index)) if wrench is None else np.asarray(wrench, float), verbs)


def test_a_sub_goal_earns_its_reward_once_on_the_step_it_completes_more_when_sooner() -> None:
    # pick completes 2 s in (half its 4 s budget); align completes 3 s in, past its 2 s budget
    t = trace([0, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1, 2], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 1, 1])
    rewards = step_rewards(t, CONFIG)
    assert rewards[4] == pytest.approx(1.0 + 0.5 * 0.5) and rewards[11] == pytest.approx(1.0)
    assert np.count_nonzero(rewards) == 2 and rewards.sum() == pytest.approx(2.25)


def test_a_verdict_that_stays_complete_is_not_paid_again() -> None:
    t = trace([0, 0, 0, 0, 1], [0, 1, 1, 1, 0])  # the supervisor advances three steps late
    assert np.flatnonzero(step_rewards(t, CONFIG)).tolist() == [1]


def test_force_past_the_limit_costs_alpha_per_unit_per_step_and_below_it_nothing() -> None:
    t = trace([0, 0, 0, 0], [0, 0, 0, 0], wrench=[0.5, 1.0, 1.25, 2.0])
    assert step_rewards(t, CONFIG).tolist() == pytest.approx([0.0, 0.0, -0.5, -2.0])


def test_forcing_a_completion_earns_less_than_completing_cleanly() -> None:
    clean = trace([0, 0, 1], [0, 1, 0], wrench=[0.4, 0.8, 0.0])
    forced = trace([0, 0, 1], [0, 1, 0], wrench=[1.4, 1.8, 0.0])
    assert step_rewards(forced, CONFIG).sum() < step_rewards(clean, CONFIG).sum() - 2.0


def test_on_ticks_a_completion_pays_the_decision_before_it_and_shows_in_the_progress_of_the_tick_after() -> None:
    t = trace([0, 0, 0, 1], [0, 0, 1, 0], dt=0.1)  # pick completes at 0.2 s
    ticks = np.array([0.0, 1 / 15, 2 / 15, 3 / 15, 4 / 15])  # 0.2 s lies in (2/15, 3/15]
    assert np.flatnonzero(step_rewards(t, CONFIG, ticks)).tolist() == [2]  # tick 2's decision led to it
    assert chain_progress(t, ticks).tolist() == [0.0, 0.0, 0.0, 0.5, 0.5]  # complete from tick 3 on
    early = trace([0, 1], [1, 0], dt=0.1)  # before the first tick, and past the last: clipped to the ends
    assert np.flatnonzero(step_rewards(early, CONFIG, np.array([0.05, 0.06]))).tolist() == [0]


@pytest.mark.parametrize("success, reason, terminal", [(True, "complete", True), (False, "complete", True),
                                                       (False, "timeout", False)])
def test_an_episode_is_terminal_when_its_chain_completes_with_a_violation_or_not(tmp_path, success, reason,
                                                                                 terminal) -> None:
    from synthetic_bags import BagSpec, write_bag  # noqa: PLC0415 (the bag writer: only this test)

    from facet0_policy.data.bag import read_episode  # noqa: PLC0415
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415
    from facet0_policy.data.sampling import cut_episode  # noqa: PLC0415
    from facet0_policy.refine.labels import label_episode  # noqa: PLC0415

    episode = read_episode(write_bag(tmp_path / "bag", BagSpec(success=success, reason=reason)))
    assert (episode.success, episode.complete) == (success, reason == "complete")
    config = RewardConfig.load(REPO / "params" / "refine" / "reward.yaml")
    labels = label_episode(episode, cut_episode(episode, SampleConfig()), config, CreditConfig())
    assert labels.terminal == terminal  # a violation costs reward; it does not make the end a truncation


def test_a_sub_goal_without_a_budget_and_bad_config_values_are_named() -> None:
    with pytest.raises(KeyError, match="'press'.*'align', 'pick'"):
        step_rewards(trace([0, 0], [0, 1], verbs=("press",)), CONFIG)
    with pytest.raises(ValueError, match=r"RewardConfig.alpha = -1.0, allowed \[0.0, 100.0\]"):
        RewardConfig(alpha=-1.0)
    with pytest.raises(ValueError, match=r"RewardConfig.t_max_s\['hold'\] = 0.0, allowed \[0.01, 600.0\]"):
        RewardConfig(t_max_s={"hold": 0.0})
    with pytest.raises(ValueError, match="must not decrease"):
        JudgeTrace(np.array([1.0, 0.5]), np.zeros(2, int), np.zeros(2, bool), np.zeros(2), ("pick",))


def test_the_shipped_reward_config_budgets_every_verb_of_every_task(tmp_path) -> None:
    config = RewardConfig.load(REPO / "params" / "refine" / "reward.yaml")
    for name in TASKS.names():
        for goal in TASKS.get(name).subgoals:
            assert config.budget(goal.verb) > 0
    (tmp_path / "bad.yaml").write_text("alpha: 1.0\ngamma: 0.9\n")
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['gamma'\]"):
        RewardConfig.load(tmp_path / "bad.yaml")


def test_the_shipped_credit_config_loads_and_bad_values_are_named() -> None:
    config = CreditConfig.load(REPO / "params" / "refine" / "credit.yaml")
    assert config.credit_horizon < 50 and 0.0 < config.positive_rate <= 1.0
    with pytest.raises(ValueError, match=r"CreditConfig.credit_horizon = 50, allowed \[1, 49\]"):
        CreditConfig(credit_horizon=50)
    with pytest.raises(ValueError, match=r"CreditConfig.intensity_window = 2.5"):
        CreditConfig(intensity_window=2.5)


def test_contact_intensity_rises_at_a_contact_onset_above_sensor_noise_and_stays_in_0_1() -> None:
    rng = np.random.default_rng(0)
    wrench = rng.normal(0.0, 0.05, (200, 6))
    wrench[120:, 2] += np.arange(80) * 1.0  # a press ramps up by 1 N a step from step 120
    intensity = contact_intensity(wrench, window=5, saturation=1.0)
    assert 0.0 <= intensity.min() and intensity.max() <= 1.0
    assert intensity[10:115].max() < 0.4 < 0.8 < intensity[125:].min()
    causal = contact_intensity(wrench[:121], window=5, saturation=1.0)
    assert np.array_equal(causal, intensity[:121])  # no step reads the future


def test_credit_is_the_undiscounted_n_step_reward_plus_the_value_gain() -> None:
    rewards = np.array([0.0, 1.0, 0.0, 0.0, 2.0])
    values = np.array([1.0, 0.5, 0.5, 0.25, 0.0])
    scores = credit_scores(rewards, values, horizon=2, terminal=True)
    assert scores.tolist() == pytest.approx([1.0 + 0.5 - 1.0, 1.0 + 0.25 - 0.5, 0.0 + 0.0 - 0.5,
                                             2.0 + 0.0 - 0.25, 2.0 + 0.0 - 0.0])
    truncated = credit_scores(rewards, values, horizon=2, terminal=False)
    assert truncated[-1] == pytest.approx(2.0 + values[-1] - values[-1])


def test_positive_labels_are_drawn_within_each_regime_where_a_global_threshold_takes_only_free_space() -> None:
    # 900 free-space frames making fast visible progress, 100 contact frames whose credit is small in absolute
    # terms but spread: a global top 20 % is all free space
    rng = np.random.default_rng(1)
    in_contact = np.zeros(1000, bool)
    in_contact[900:] = True
    scores = np.where(in_contact, rng.normal(0.0, 0.05, 1000), rng.normal(1.0, 0.2, 1000))
    global_top = scores >= np.quantile(scores, 0.8)
    assert not np.any(global_top & in_contact)
    labels = positive_labels(scores, in_contact, rate=0.2)
    assert labels.mean() == pytest.approx(0.2)
    assert labels[in_contact].mean() == pytest.approx(0.2) and labels[~in_contact].mean() == pytest.approx(0.2)
    contact_scores = scores[in_contact]
    assert contact_scores[labels[in_contact]].min() >= contact_scores[~labels[in_contact]].max()


@pytest.mark.slow
@pytest.mark.timeout(480)  # a whole-cell recording: 22 s of sim time in the plain loop
def test_a_recorded_trials_rewards_pay_each_completed_sub_goal_once_as_its_duration_says(tmp_path) -> None:
    from facet0_policy.data.bag import read_episode  # noqa: PLC0415 (only this test)
    from facet0_policy.data.config import SampleConfig  # noqa: PLC0415 (as above)
    from facet0_policy.data.sampling import cut_episode  # noqa: PLC0415 (as above)
    from facet0_policy.refine.labels import episode_rewards, judge_trace, label_episode  # noqa: PLC0415 (as above)
    from facet0_ros.demos.record import PLAIN, EpisodePlan, record_batch  # noqa: PLC0415 (as above)

    (outcome,) = record_batch([EpisodePlan("ram", 3, False)], str(tmp_path), PLAIN, max_trial_time=22.0)
    episode = read_episode(tmp_path / outcome.name)
    marks = sorted(episode.subgoals, key=lambda m: m.time_s)
    assert [m.index for m in marks] == list(range(len(marks))) and len(marks) >= 3  # pick and hold within 22 s
    timeline = cut_episode(episode, SampleConfig.from_params())
    config = RewardConfig.load(REPO / "params" / "refine" / "reward.yaml")
    rewards = episode_rewards(episode, timeline.tick_time(np.arange(timeline.ticks)), config)
    paid = rewards[rewards > 0]
    assert len(paid) == len(marks) - 1 and np.all(rewards >= 0)  # each advance follows one completion; no force
    durations = [after.time_s - before.time_s for before, after in zip(marks, marks[1:])]
    expected = [1.0 + config.beta * max(0.0, 1.0 - d / config.budget(m.verb)) for m, d in zip(marks, durations)]
    assert paid.tolist() == pytest.approx(expected, abs=0.01)
    chain = tuple(g.verb for g in TASKS.get("ram").subgoals)
    assert judge_trace(episode).verbs == chain[:len(marks)]  # the sub-goals the trial reached
    labels = label_episode(episode, timeline, config, CreditConfig.load(REPO / "params" / "refine" / "credit.yaml"))
    assert labels.rewards.tolist() == rewards.tolist() and len(labels.intensity) == timeline.ticks
    assert not labels.terminal and not labels.intervened.any()  # a 22 s trial times out; the expert drove all along
    # Both regimes occur. (With the expert of issue #24 the regime reads "contact" on 76 % of the pick's ticks,
    # free space included: its executed targets advance in bursts, 8.4 / 0 / 2.9 / 0 mm per safety step, and the
    # tool's inertia reads more than 1 N of wrench change per tick; the old expert's ramp was a minority.)
    assert labels.in_contact.any() and not labels.in_contact.all()
