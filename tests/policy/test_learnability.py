"""``facet0 dataset info --learnability``: the held-out residual of the fixed MLP, the folds, the privileged
features' alignment and the image-to-state lag."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import torch
from synthetic_bags import BagSpec, write_bag

from facet0_policy.data.build import build_dataset
from facet0_policy.data.learnability import FitConfig, dataset_samples, episode_folds, learnability
from facet0_policy.data.privileged import Samples
from facet0_policy.interface import exp3, log3

ROWS = (0, 7, 49)
PART_X = 13  # the part's x among the features: after the TCP position (3), rotation (9) and opening (1)


@pytest.fixture(autouse=True)
def _one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _samples(labels: str, episodes: int = 8, per_episode: int = 60, seed: int = 0) -> Samples:
    """Samples of one sub-goal whose rows are a smooth function of the features ("function"), noise independent
    of them ("noise"), or a constant per episode that only the episode's own code in the features tells
    ("episode")."""
    rng = np.random.default_rng(seed)
    n, r = episodes * per_episode, len(ROWS)
    episode = np.repeat([f"ep{i}" for i in range(episodes)], per_episode).astype(object)
    code = np.repeat(rng.normal(size=(episodes, 3)), per_episode, axis=0) * (labels == "episode")
    tcp, part = rng.uniform(-0.02, 0.02, (n, 3)), rng.uniform(-0.02, 0.02, (n, 3))
    tcp_rotation = exp3(rng.uniform(-0.1, 0.1, (n, 3)))
    features = np.concatenate([tcp, tcp_rotation.reshape(n, 9), part, code], axis=1)
    scale = 0.3 + 0.3 * np.array(ROWS, float)[None, :, None] / 49.0
    if labels == "function":
        offset, turn = scale * (part - tcp)[:, None, :], scale * (5.0 * part)[:, None, :]
    elif labels == "noise":
        offset = rng.normal(0.0, 0.01, (n, r, 3)) - tcp[:, None, :]
        turn = log3(np.swapaxes(tcp_rotation, 1, 2)[:, None] @ exp3(rng.normal(0.0, 0.05, (n, r, 3))))
    else:
        offset = np.repeat(rng.normal(0.0, 0.01, (episodes, r, 3)), per_episode, axis=0) - tcp[:, None, :]
        turn = np.zeros((n, r, 3))
    return Samples(episode=episode, task=np.full(n, "ram", object), subgoal=np.zeros(n, np.int64),
                   verb=np.full(n, "hold", object), features=features, tcp=tcp, tcp_rotation=tcp_rotation,
                   label=tcp[:, None, :] + offset, label_rotation=tcp_rotation[:, None] @ exp3(turn),
                   label_valid=np.ones((n, r), bool), stationary=np.arange(n) % 4 == 0, lag_s=np.zeros(n))


def _ratios(report: dict) -> np.ndarray:
    """(rows, 2) residual / spread, position and rotation, of the report's one group."""
    (group,) = report["groups"]
    return np.array([[row["ratio_mm"], row["ratio_deg"]] for row in group["rows"].values()])


def test_labels_that_are_a_function_of_the_features_leave_almost_no_held_out_residual():
    report = learnability(_samples("function"))
    assert np.all(_ratios(report) < 0.1), _ratios(report)
    (group,) = report["groups"]
    assert group["folds"] == 4 and group["episodes"] == 8 and group["stationary_share"] == pytest.approx(0.25)


def test_labels_that_are_noise_leave_a_residual_as_large_as_their_spread():
    ratios = _ratios(learnability(_samples("noise")))
    assert np.all((ratios > 0.85) & (ratios < 1.6)), ratios


def test_folds_hold_whole_episodes_out_so_what_only_an_episode_shows_is_not_learned():
    samples = _samples("episode")
    folds = episode_folds(samples.episode, 4, seed=0)
    for name in set(samples.episode.tolist()):
        assert len(set(folds[samples.episode == name].tolist())) == 1  # no episode on both sides
    assert sorted(set(folds.tolist())) == [0, 1, 2, 3]
    assert np.all(_ratios(learnability(samples))[:, 0] > 0.7)  # a split by sample would memorise the codes
    assert sorted(set(episode_folds(samples.episode[:120], 4, seed=0).tolist())) == [0, 1]  # 2 episodes: 2 folds


def _dataset(tmp_path, offsets: dict[str, float]):
    bags = [write_bag(tmp_path / "bags" / name, BagSpec(frame_offset_s=offset, expert_view=True))
            for name, offset in offsets.items()]
    build_dataset(bags, tmp_path / "dataset")
    return tmp_path / "dataset"


def test_the_image_lag_is_the_injected_frame_offset_and_the_view_is_the_latest_at_or_before_the_tick(tmp_path):
    root = _dataset(tmp_path, {"early": 0.010, "late": 0.040})
    samples, without_view = dataset_samples(root)
    early, late = (samples.select(samples.episode == name) for name in ("early", "late"))
    np.testing.assert_allclose(late.lag_s - early.lag_s, 0.030, atol=1e-6)  # the same ticks, frames 30 ms older
    for part, offset in ((early, 0.010), (late, 0.040)):
        assert np.all((part.lag_s <= offset + 1e-6) & (part.lag_s >= offset - 0.005))  # the state: 5 ms grid
    report = learnability(samples, FitConfig(epochs=2))
    assert report["lag"]["ram"]["episodes"]["late"]["p50_ms"] == pytest.approx(
        1e3 * float(np.median(late.lag_s)))
    pose_s, view_s = early.features[:, 0], early.features[:, PART_X]  # TCP x: the pose's stamp; part x: the view's
    tick_s = np.ceil(pose_s * 15.0 - 1e-6) / 15.0  # the pose is the latest at or before the tick, on a 5 ms grid
    np.testing.assert_allclose(view_s, np.floor(tick_s / 0.05 + 1e-6) * 0.05, atol=1e-9)  # the latest, not a later
    assert without_view == {"early": 0, "late": 0}


def test_the_command_prints_the_table_and_json(tmp_path):
    root = _dataset(tmp_path, {"a": 0.01, "b": 0.02})
    command = [sys.executable, "-m", "facet0_ros.commands.cli", "dataset", "info", str(root), "--learnability",
               "--epochs", "2", "--no-progress"]
    table = subprocess.run(command, capture_output=True, text=True, timeout=120)
    assert table.returncode == 0, table.stderr
    assert "resid mm" in table.stdout and "image-to-state lag" in table.stdout
    report = json.loads(subprocess.run([*command, "--json"], capture_output=True, text=True, timeout=120).stdout)
    assert {g["subgoal"] for g in report["groups"]} == {0, 1} and report["groups"][0]["folds"] == 2
    assert set(report["groups"][0]["rows"]) == {"0", "7", "49"}
    assert report["lag"]["ram"]["episodes"].keys() == {"a", "b"}
    info = subprocess.run([*command[:-4], "--json"], capture_output=True, text=True, timeout=60)
    assert json.loads(info.stdout)["samples"] == sum(g["samples"] for g in report["groups"])
    helped = subprocess.run([sys.executable, "-m", "facet0_ros.commands.cli", "dataset", "info", "--help"],
                            capture_output=True, text=True, timeout=60).stdout
    assert "stationary" in helped and "res/spr" in helped and "lag" in helped
