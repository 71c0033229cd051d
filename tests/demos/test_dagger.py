"""``facet0 dagger``: a tiny round end to end (episodes mixing the student and the expert, plan labels, fine-tune,
evaluation, table), and the mixture's draw."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from tiny_policy import IMAGE_SIZE, tiny_config, train_tiny

from facet0_policy.data.bag import read_episode
from facet0_policy.data.build import BuildOptions, build_dataset
from facet0_policy.data.config import SampleConfig
from facet0_policy.data.store import Manifest, StoredEpisode, episode_dir
from facet0_ros.commands.cli import main
from facet0_ros.demos.takeover import DecisionMix
from facet0_ros.expert_labels import plan_labels

STATE = {"scene_input": "privileged", "views": []}


def test_the_mixture_gives_the_expert_a_beta_share_of_one_second_segments_the_same_for_both_slots_and_seeds(
        ) -> None:
    mix = DecisionMix(0.3, 0.1)
    mix.reset(7)

    class At:
        def __init__(self, t: float) -> None:
            self.time_s = t

    coarse = [mix.learned_drives_at(At(0.1 * k)) for k in range(2000)]
    assert 0.65 < np.mean(coarse) < 0.75  # the student drives 1 - beta of the decisions
    segments = np.reshape(coarse, (-1, 10))
    assert np.all(segments == segments[:, :1])  # in whole 1 s segments: ten decisions of one driver
    assert [mix.learned_drives_at(At(0.1 * k + 0.05)) for k in range(2000)] == coarse  # the refinement agrees
    mix.reset(8)
    assert [mix.learned_drives_at(At(0.1 * k)) for k in range(2000)] != coarse
    with pytest.raises(ValueError, match="beta"):
        DecisionMix(1.5, 0.1)


@pytest.mark.slow
def test_a_tiny_round_runs_end_to_end_and_labels_every_tick_with_the_experts_plan(tmp_path: Path) -> None:
    from synthetic_bags import BagSpec, write_bag  # noqa: PLC0415

    views = {"scene_left": IMAGE_SIZE, "scene_right": IMAGE_SIZE, "wrist": IMAGE_SIZE}
    bags = [write_bag(tmp_path / "bags" / f"ram_{seed:06d}", BagSpec(seed=seed, views=views, expert_view=True))
            for seed in range(1, 5)]
    build_dataset(bags, tmp_path / "synthetic", BuildOptions(config=SampleConfig(), val_fraction=0.25))
    student = train_tiny(tmp_path / "synthetic", tmp_path / "student", "coarse", **STATE)
    config = tmp_path / "tiny_state.yaml"
    config.write_text(yaml.safe_dump({**tiny_config("coarse", **STATE).to_dict(), "action_target": "planned"}))
    out = tmp_path / "dagger"
    before = (tmp_path / "synthetic" / "dataset.json").read_bytes()
    code = main(["dagger", "--policy", "state", "--checkpoint", str(student), "--task", "ram", "--rounds", "1",
                 "--episodes", "1", "--beta", "0.5", "--steps", "12", "--eval-trials", "1", "--timeout", "4",
                 "--train-config", str(config), "--dataset", str(tmp_path / "synthetic"), "-o", str(out)])
    assert code == 0
    # round 0's dataset started as a hard-linked copy of --dataset; its build (the synthetic bags are not among its
    # bags, so it drops them) left the source as it was
    assert (tmp_path / "synthetic" / "dataset.json").read_bytes() == before
    assert len(Manifest.load(tmp_path / "synthetic").built()) == 4
    for entry in Manifest.load(tmp_path / "synthetic").built():
        assert StoredEpisode(episode_dir(tmp_path / "synthetic", entry["id"])).timeline.accepted.size
    table = (out / "table.md").read_text()
    assert "| plain BC |" in table and "| DAgger round 0 (beta 0.5) |" in table
    assert (out / "round_0" / "train" / "checkpoint" / "checkpoint.json").is_file()
    manifest = Manifest.load(out / "round_0" / "dataset")
    assert manifest.config.labels == "plan" and len(manifest.built()) == 1
    stored = StoredEpisode(episode_dir(out / "round_0" / "dataset", manifest.built()[0]["id"]))
    bag = Path(stored.info["bag"])
    timeline = stored.timeline
    expected = plan_labels(bag, read_episode(bag, SampleConfig().views), timeline, 50)
    np.testing.assert_array_equal(timeline.plan, expected)  # the labels: the expert's plan at each tick's state
    mix = DecisionMix(0.5, 0.1)
    mix.reset(stored.info["seed"])

    class At:
        def __init__(self, t: float) -> None:
            self.time_s = t

    ticks = timeline.accepted
    student_ticks = ticks[[mix.learned_drives_at(At(float(timeline.tick_time(t)) - 1e-3)) for t in ticks]]
    assert student_ticks.size > 5
    moved = np.linalg.norm(timeline.action[student_ticks, :3] - timeline.plan[student_ticks, 0, :3], axis=1)
    assert np.median(moved) > 1e-3  # where the student drove, the executed rows are not the labels


def test_a_copied_dataset_shares_the_episode_files_and_a_build_into_it_leaves_the_source_as_it_was(tmp_path) -> None:
    from synthetic_bags import BagSpec, write_bag  # noqa: PLC0415

    from facet0_ros.commands.dagger import copy_dataset  # noqa: PLC0415

    bags = [write_bag(tmp_path / "bags" / f"ram_{seed:06d}", BagSpec(seed=seed)) for seed in range(1, 4)]
    options = BuildOptions(config=SampleConfig(), val_fraction=0.25)
    build_dataset(bags[:2], tmp_path / "source", options)
    manifest = (tmp_path / "source" / "dataset.json").read_bytes()
    copy_dataset(tmp_path / "source", tmp_path / "copy")
    shared = [p for p in (tmp_path / "copy" / "episodes").rglob("*") if p.is_file()]
    assert shared and all(p.stat().st_nlink == 2 for p in shared)  # linked, not copied
    assert (tmp_path / "copy" / "dataset.json").stat().st_nlink == 1  # the manifest: a copy of its own
    report = build_dataset(bags, tmp_path / "copy", options)
    assert sorted(report.unchanged) == sorted(e["id"] for e in Manifest.load(tmp_path / "source").built())
    assert len(report.built) == 1  # only the bag the source lacks
    assert (tmp_path / "source" / "dataset.json").read_bytes() == manifest
    assert len(Manifest.load(tmp_path / "copy").built()) == 3


def test_the_shipped_fine_tune_overrides_are_train_config_fields_over_the_students_own() -> None:
    from facet0_policy.train.config import TrainConfig  # noqa: PLC0415 (torch-free, but only here)
    from msg_schemas.share import params_dir  # noqa: PLC0415

    overrides = yaml.safe_load((params_dir() / "train" / "dagger.yaml").read_text())
    own = tiny_config("coarse", **STATE).to_dict() | {"per_verb_stats": True}
    config = TrainConfig.from_dict({**own, **overrides, "steps": 7}, "test")
    assert config.target_clip == 20.0 and config.lr == overrides["lr"] and config.steps == 7
    assert config.per_verb_stats and config.model == TrainConfig.from_dict(own, "own").model  # the student's kind kept
