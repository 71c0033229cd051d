"""Local adaptation end to end on synthetic demonstrations: the actor's data from a dataset, the task box, the
bottleneck and TD3 fitted, the adapted folder saved and loaded, and the ``local-actor`` backend's chunk: one
bounded target on every row, its rotation the reference's."""
from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_policy import IMAGE_SIZE, TINY_ACTOR_FIELDS, tiny_adaptation_data, tiny_dataset, train_tiny

from facet0_policy.adapt.actor import LocalActor, LocalActorConfig
from facet0_policy.adapt.data import POSITION_MARGIN_M, AdaptationData, action_box
from facet0_policy.adapt.train import (
    AdaptedActor,
    load_frozen_bottleneck,
    load_learner,
    save_frozen_bottleneck,
    train_actor,
    train_bottleneck,
)
from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.data.loader import SampleDataset
from facet0_policy.interface import BackendConfig, MissingInput, PolicyObservation, data_ticks, make_backend
from facet0_ros.commands.cli import main as facet0
from facet0_sim.tasks import TASKS
from msg_schemas.share import params_dir

CONFIG = LocalActorConfig(**TINY_ACTOR_FIELDS)


@pytest.fixture(scope="module")
def demos(tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("adapt")
    dataset = tiny_dataset(root)
    coarse = train_tiny(dataset, root / "coarse", "coarse", steps=2)
    return {"root": root, "dataset": dataset, "coarse": coarse, "data": tiny_adaptation_data(dataset, coarse)}


def test_every_accepted_tick_is_a_row_with_its_applied_target_and_the_next_one(demos) -> None:
    data, samples = demos["data"], SampleDataset(demos["dataset"], "all", images=False)
    assert len(data) == len(samples) and data.behaviour_cloning.all()
    assert np.allclose(data.applied[5], samples.sample(5)["target"][0, :7], atol=1e-6)
    first = samples.episodes[0].timeline.accepted.size
    assert data.next_row[0] == 1 and data.next_row[first - 1] == -1 and data.next_row[first] == first + 1
    assert np.isfinite(data.reference).all() and data.representation.shape[1] == 16
    both = AdaptationData.concatenate([data, data])
    assert len(both) == 2 * len(data) and both.next_row[len(data)] == len(data) + 1 and both.next_row[-1] == -1


def test_the_box_holds_the_demonstrations_with_a_margin_and_leaves_the_rotation_to_the_reference(demos) -> None:
    applied = demos["data"].applied
    low, high = action_box(applied)
    assert np.allclose(low[:3], applied[:, :3].min(0) - POSITION_MARGIN_M, atol=1e-6)
    assert np.allclose(high[:3], applied[:, :3].max(0) + POSITION_MARGIN_M, atol=1e-6)
    assert (low[3:6] == -np.pi).all() and (high[3:6] == np.pi).all() and (low[6], high[6]) == (0.0, 1.0)


def _observation(coarse_chunk: np.ndarray | None) -> PolicyObservation:
    views = ("scene_left", "scene_right", "wrist")
    return PolicyObservation(
        time_s=1.0, images={v: np.full((IMAGE_SIZE, IMAGE_SIZE, 3), 90, np.uint8) for v in views},
        image_age_s={v: 0.0 for v in views}, image_mask=np.ones(3, bool), instruction="pick up the RAM and install it",
        subgoal=TASKS.get("ram").subgoals[2], subgoal_index=2, task_rotation=np.eye(3),
        kinematic_state=np.array([0.4, 0.05, 0.2, np.pi, 0.0, 0.0, 0.5]), state_valid=True,
        wrench_ticks_s=data_ticks(1.0, 10), wrench_history=np.zeros((10, 6)), wrench_mask=np.ones(10, bool),
        coarse_chunk=coarse_chunk, views=views)


def test_the_adapted_actor_trains_saves_loads_and_runs_bounded_in_the_refinement_slot(demos, tmp_path) -> None:
    data = demos["data"]
    adapted = AdaptedActor(CONFIG, train_bottleneck(data.representation, CONFIG, steps=20), LocalActor(CONFIG),
                           *action_box(data.applied), coarse_checkpoint=str(demos["coarse"]))
    learner = load_learner(tmp_path / "none", adapted)
    log = train_actor(data, adapted, learner, updates=30, batch_size=16)
    assert log[-1]["update"] == 30 and {"critic", "q", "bc", "pred"} <= set(log[-1])
    adapted.save(tmp_path / "actor", learner)
    again = load_learner(tmp_path / "actor", AdaptedActor.load(tmp_path / "actor"))
    assert all(np.array_equal(a.detach().numpy(), b.detach().numpy())
               for a, b in zip(again.critic.parameters(), learner.critic.parameters()))

    backend = make_backend("local-actor", BackendConfig(checkpoint=str(tmp_path / "actor")))
    reference = np.tile(np.array([0.41, 0.06, 0.19, np.pi - 0.1, 0.05, 0.0, 0.3, 0, 0, 0, 0, 0, 0]), (50, 1))
    chunk = backend.infer(_observation(reference))
    low, high = adapted.a_min, adapted.a_max
    assert chunk.shape == (50, 13) and (chunk == chunk[0]).all()  # one target, held
    assert ((chunk[0, :7] >= low - 1e-9) & (chunk[0, :7] <= high + 1e-9)).all()
    assert np.allclose(chunk[0, 3:6], reference[0, 3:6])  # the rotation is the reference's
    with pytest.raises(MissingInput, match="coarse chunk"):
        backend.infer(_observation(None))
    explorer = AdaptedActor.load(tmp_path / "actor").with_exploration(0.5)
    explorer.save(tmp_path / "explore")
    noisy = make_backend("local-actor", BackendConfig(checkpoint=str(tmp_path / "explore")))
    first = noisy.infer(_observation(reference))
    assert not np.allclose(first[0, :3], chunk[0, :3])
    noisy.reset()
    assert np.array_equal(noisy.infer(_observation(reference)), first)  # seeded per trial


def test_a_bottleneck_frozen_beside_the_coarse_checkpoint_loads_and_adaptation_then_trains_the_actor_alone(
        demos, tmp_path) -> None:
    checkpoint = tmp_path / "refined"
    shutil.copytree(demos["coarse"], checkpoint)
    assert load_frozen_bottleneck(checkpoint, CONFIG) is None  # none saved: adaptation fits its own
    fitted = train_bottleneck(demos["data"].representation, CONFIG, steps=5)
    save_frozen_bottleneck(fitted, checkpoint)
    frozen = load_frozen_bottleneck(checkpoint, CONFIG)
    h = torch.from_numpy(demos["data"].representation[:4]).float()
    assert torch.equal(frozen(h), fitted(h)) and not any(p.requires_grad for p in frozen.parameters())
    adapted = AdaptedActor(CONFIG, frozen, LocalActor(CONFIG), *action_box(demos["data"].applied),
                           coarse_checkpoint=str(checkpoint), bottleneck_frozen=True)
    adapted.save(tmp_path / "actor")
    loaded = AdaptedActor.load(tmp_path / "actor")
    assert loaded.bottleneck_frozen and loaded.trained_modules == [loaded.actor]
    assert loaded.frozen_modules == [loaded.bottleneck]
    unfrozen = dataclasses.replace(loaded, bottleneck_frozen=False)
    assert unfrozen.trained_modules == [unfrozen.actor, unfrozen.bottleneck] and unfrozen.frozen_modules == []
    with pytest.raises(ValueError, match="facet_width"):
        load_frozen_bottleneck(checkpoint, dataclasses.replace(CONFIG, facet_width=CONFIG.facet_width + 1))


def test_facet0_adapt_refuses_a_missing_variant_before_recording(tmp_path, capsys) -> None:
    code = facet0(["adapt", "--task", "ram", "--variant", str(tmp_path / "nope.yaml"), "-o", str(tmp_path / "o")])
    assert code == 2 and "--variant" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_the_local_actor_config_file_loads_and_sizes_the_actor_for_the_shipped_model() -> None:
    config = LocalActorConfig.load(params_dir() / "adapt" / "local_actor.yaml")
    assert config.representation_width == load_checkpoint(
        Path(__file__).resolve().parents[2] / "facet0_policy" / "checkpoints" / "align_coarse").model_config["width"]
    with pytest.raises(ValueError, match="hidden"):
        dataclasses.replace(config, hidden=0)
