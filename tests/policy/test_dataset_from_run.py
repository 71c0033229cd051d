"""A lockstep ``facet0 run`` bag builds into samples whose actions pair with their ticks to within one 15 Hz tick."""
from __future__ import annotations

import io

import numpy as np
import pytest

from facet0_policy.data.bag import read_episode
from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.loader import SampleDataset
from facet0_policy.data.sampling import cut_episode, sample_window
from facet0_ros.commands.run import RunOptions, run


@pytest.mark.slow
def test_a_lockstep_run_bag_builds_into_samples_paired_within_one_tick(tmp_path):
    options = RunOptions(task="ram", trials=1, mode="lockstep", seed=3, record=True, trial_timeout_s=4.0,
                         runs_dir=tmp_path / "runs")
    assert run(options, json_output=True, stdout=io.StringIO()) == 0
    (bag,) = (tmp_path / "runs").glob("*/bag_trial1")
    report = build_dataset([bag], tmp_path / "ds", BuildOptions(include_failed=True))  # a 4 s trial times out
    assert report.skipped == [] and report.samples_built > 30
    dataset = SampleDataset(tmp_path / "ds", "all")
    assert len(dataset) == report.samples_built
    episode = read_episode(bag)
    timeline = cut_episode(episode, SampleConfig.from_params())
    assert episode.task == "ram" and episode.seed == 3
    lags = []
    for tick in timeline.accepted:
        sample = sample_window(timeline, int(tick), 50)
        rows = np.flatnonzero(sample["action_mask"])
        applied = timeline.action_time_s[np.minimum(tick + rows, timeline.ticks - 1)]
        lags.append(timeline.tick_time(tick + rows) - applied)
    lags = np.concatenate(lags)
    assert lags.size and np.all(lags >= -1e-9) and np.all(lags < 1.0 / 15.0)  # applied at or before the tick
    sample = dataset.sample(len(dataset) // 2)
    assert sample["instruction"] == "pick up the RAM and install it" and sample["target"].shape == (50, 13)
    assert {v: sample["images"][v].ndim for v in ("scene_left", "scene_right", "wrist")} == \
        {"scene_left": 3, "scene_right": 3, "wrist": 3}
