"""``facet0 dataset build --labels plan`` on a recorded demonstration: every tick labelled with the expert's plan
for that tick's state, the frames and the state of a sample from one control step."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.learnability import dataset_samples
from facet0_policy.data.sampling import sample_window
from facet0_policy.data.store import Manifest, StoredEpisode, episode_dir
from facet0_policy.interface import exp3
from facet0_ros.bag import BagReader
from facet0_ros.expert_view import expert_observation
from facet0_sim.expert import ExpertConfig, ScriptedExpert
from facet0_sim.fixtures import make_fixture
from msg_schemas.wire import decode_expert_view

SEED = 5


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> StoredEpisode:
    """One RAM recovery episode (perturbed windows) through the pick and the hold, built with plan labels."""
    root = tmp_path_factory.mktemp("plan_labels")
    command = [sys.executable, "-m", "facet0_ros.commands.cli", "demos", "record", "--task", "ram", "--episodes", "1",
               "--seed", str(SEED), "--perturb", "1", "--timeout", "9", "-o", str(root / "bags")]
    result = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    options = BuildOptions(SampleConfig.from_params(labels="plan"), val_fraction=0.0, include_failed=True)
    report = build_dataset([root / "bags"], root / "dataset", options)
    assert report.built and not report.skipped, report.summary()
    (entry,) = Manifest.load(root / "dataset").built()
    return StoredEpisode(episode_dir(root / "dataset", entry["id"]))


def test_the_frames_and_the_state_of_every_sample_come_from_one_control_step(dataset: StoredEpisode) -> None:
    samples, _ = dataset_samples(dataset.folder.parent.parent)
    assert len(samples) > 100
    np.testing.assert_allclose(samples.lag_s, 0.0, atol=1e-9)
    timeline = dataset.timeline
    ticks = np.asarray(timeline.tick_time(timeline.accepted))
    for view in dataset.config.views:
        stamps = dataset.arrays[f"frame_stamps.{view}"][dataset.arrays[f"frame_index.{view}"][timeline.accepted]]
        assert np.all(stamps <= ticks + 1e-9) and np.all(ticks - stamps < 0.005)  # the last step at or before


def _views(bag: Path) -> tuple[list, np.ndarray, np.ndarray]:
    """The bag's expert views, and its TCP poses ((N,) stamps, (N, 7) position + quaternion xyzw)."""
    views, poses = [], []
    for message, decoded in BagReader(bag).decoded(["/sim/expert_view", "/arm/ee_pose"]):
        if message.topic == "/sim/expert_view":
            views.append(decode_expert_view(decoded))
        else:
            p, q = decoded.pose.position, decoded.pose.orientation
            stamp = decoded.header.stamp.sec + decoded.header.stamp.nanosec * 1e-9
            poses.append((stamp, p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    poses = np.array(sorted(poses))
    return sorted(views, key=lambda v: v.stamp_s), poses[:, 0], poses[:, 1:]


def test_each_label_is_the_experts_plan_for_its_ticks_state_not_the_executed_rows(dataset: StoredEpisode) -> None:
    timeline = dataset.timeline
    views, pose_s, poses = _views(Path(dataset.info["bag"]))
    expert = ScriptedExpert(make_fixture("ram"), replace(ExpertConfig(), horizon=dataset.config.horizon))
    labelled = np.all(np.isfinite(timeline.plan[:, :, 0]), axis=1)
    first_view = np.searchsorted(timeline.tick_time(np.arange(timeline.ticks)), views[0].stamp_s - 1e-9)
    np.testing.assert_array_equal(labelled, np.arange(timeline.ticks) >= first_view)  # every tick from the first view
    accepted = timeline.accepted[labelled[timeline.accepted]]
    perturbed = accepted[~timeline.action_valid[accepted]]
    assert perturbed.size > 0  # the recovery windows mask the executed targets ...
    picked = np.linspace(0, accepted.size - 1, 6).astype(int)
    for tick in [*accepted[picked], *perturbed[:: max(1, perturbed.size // 4)]]:
        window = sample_window(timeline, int(tick), dataset.config.horizon, "planned")
        assert window["action_mask"].all()  # ... never the labels
        t = float(timeline.tick_time(tick))
        view = [v for v in views if v.stamp_s <= t + 1e-9][-1]
        state = timeline.state[tick]
        tcp = (state[:3], exp3(state[3:6]))
        part = view.part_pose
        if view.part_held:  # the part moved with the TCP since the view
            then = poses[np.searchsorted(pose_s, view.stamp_s + 1e-9) - 1]
            r_then = pin.Quaternion(then[6], *then[3:6]).toRotationMatrix()
            part = (tcp[0] + tcp[1] @ r_then.T @ (part[0] - then[:3]), tcp[1] @ r_then.T @ part[1])
        observed = replace(expert_observation(view, int(timeline.subgoal_index[tick]), tcp, t, float(state[6])),
                           part_pose=part)
        np.testing.assert_allclose(window["target"][:, :7], expert.plan(observed), atol=2e-6)
        assert np.linalg.norm(window["target"][0, :3] - state[:3]) <= expert.config.max_row_translation + 1e-6
    executed, label = timeline.action[perturbed, :3], timeline.plan[perturbed, 0, :3]
    assert np.median(np.linalg.norm(executed - label, axis=1)) > 0.002  # the executed rows carry the offsets



def test_a_dataset_labels_an_episode_again_when_the_label_sources_version_changes(dataset: StoredEpisode,
                                                                                   monkeypatch, tmp_path) -> None:
    from facet0_policy.data import build  # noqa: PLC0415
    from facet0_ros.expert_labels import plan_labels  # noqa: PLC0415

    bag = Path(dataset.info["bag"])
    options = BuildOptions(SampleConfig.from_params(labels="plan"), val_fraction=0.0, include_failed=True)
    version = plan_labels.version()
    assert len(version) == 16 and Manifest.load(dataset.folder.parent.parent).config.label_version == version
    assert build_dataset([bag], tmp_path / "ds", options).built
    assert build_dataset([bag], tmp_path / "ds", options).unchanged  # the same expert: kept
    monkeypatch.setattr(build, "label_version", lambda name: "another expert")
    report = build_dataset([bag], tmp_path / "ds", options)
    assert report.built and not report.unchanged  # labelled again
    assert Manifest.load(tmp_path / "ds").config.label_version == "another expert"
