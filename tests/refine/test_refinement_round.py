"""Value-guided refinement end to end on synthetic bags: classifier-free guidance (s = 0 is the unguided policy
exactly), the tag in the instruction, the vocabulary grown by the fine-tune, the critic's TD term on the recorded
proposal, the labels per tick, and a whole round (dataset, transitions, critic, labels, update) that resumes."""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from tiny_policy import tiny_dataset, train_tiny

from facet0_policy.adapt.actor import LocalActorConfig
from facet0_policy.adapt.train import load_frozen_bottleneck
from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.data.loader import SampleDataset
from facet0_policy.data.store import Manifest
from facet0_policy.data.transforms import absolute_chunk
from facet0_policy.interface import BackendConfig, elapsed_rows, make_backend
from facet0_policy.model.coarse import Guidance
from facet0_policy.model.flow import masked_mse
from facet0_policy.model.vocab import POSITIVE_TAG, Tokenizer, guided_vocabulary, tagged, task_vocabulary
from facet0_policy.refine.critic import ActionWrenchCritic, CriticConfig
from facet0_policy.refine.labels import EpisodeLabels
from facet0_policy.refine.round import VARIANTS, RefineConfigs, refine_round, update_train_config
from facet0_policy.refine.transitions import Transitions, build_transitions, coarse_model, decision_rows, encode
from facet0_policy.refine.update import UpdateConfig, sample_labels
from facet0_policy.refine.value import CriticTrainConfig, critic_loss, tensors
from facet0_policy.train.data import SampleLabels
from facet0_policy.train.trainer import Trainer
from facet0_ros.commands.cli import main as facet0
from msg_schemas.share import params_dir

REFINE_PARAMS = params_dir() / "refine"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("refine")
    dataset = tiny_dataset(root, coarse_chunks=True)
    return {"root": root, "bags": root / "bags", "dataset": dataset,
            "coarse": train_tiny(dataset, root / "coarse", "coarse", steps=3)}


def _tiny_configs(variant: str = "credit") -> RefineConfigs:
    configs = RefineConfigs.load(REFINE_PARAMS, variant)
    critic = dataclasses.replace(configs.critic, steps=30, batch_size=16, width=16, atoms=11, stride=2)
    update = dataclasses.replace(configs.update, train={"steps": 4, "warmup_steps": 1, "val_every": 2,
                                                       "checkpoint_every": 2, "batch_size": 4, "threads": 1,
                                                       "workers": 0, "tag_probability": 1.0})
    return dataclasses.replace(configs, critic=critic, update=update)


def _model_batch(model, tokenizer: Tokenizer, instruction: str = "pick up the ram and install it") -> dict:
    size, views = model.config.image_size, len(model.config.views)
    g = torch.Generator().manual_seed(3)
    return {"images": torch.randint(0, 256, (1, views, size, size, 3), generator=g, dtype=torch.uint8),
            "state": torch.randn(1, 10, generator=g), "wrench_history": torch.randn(1, 10, 6, generator=g),
            "wrench_history_mask": torch.ones(1, 10, dtype=torch.bool), "subgoal": torch.tensor([1]),
            "verb": torch.tensor([2]),
            "instruction": torch.from_numpy(tokenizer.encode(instruction, model.config.instruction_length))[None]}


def test_guidance_at_s_zero_is_the_unguided_policy_exactly_and_s_one_the_tagged_branch(tiny) -> None:
    model = coarse_model(load_checkpoint(tiny["coarse"]))
    tokenizer = Tokenizer(guided_vocabulary(model.config.vocabulary))
    with torch.no_grad():  # a tag embedding, so that the tagged branch differs
        model.word_embedding = torch.nn.Embedding.from_pretrained(torch.cat(
            [model.word_embedding.weight, torch.randn(1, model.config.width)]))
    batch = _model_batch(model, tokenizer)
    tagged_ids = torch.from_numpy(tokenizer.encode(tagged("pick up the ram and install it"), 12))[None]

    def sample(guidance: Guidance | None, instruction: torch.Tensor | None = None) -> torch.Tensor:
        inputs = batch if instruction is None else {**batch, "instruction": instruction}
        return model.sample(inputs, generator=torch.Generator().manual_seed(0), guidance=guidance)

    unguided = sample(None)
    assert torch.equal(sample(Guidance(tagged_ids, 0.0)), unguided)
    assert torch.allclose(sample(Guidance(tagged_ids, 1.0)), sample(None, tagged_ids), atol=1e-5)
    assert not torch.allclose(sample(Guidance(tagged_ids, 2.0)), unguided, atol=1e-4)


def test_the_vision_critics_outputs_do_not_move_when_the_wrench_history_changes(tiny) -> None:
    model = coarse_model(load_checkpoint(tiny["coarse"]))
    assert model.wrench_encoder is not None  # the joint model reads the wrench history: h does unless told not to
    batch = _model_batch(model, Tokenizer(model.config.vocabulary))
    other = {**batch, "wrench_history": batch["wrench_history"] + 3.0}
    proposal = torch.randn(1, model.config.horizon, 16, generator=torch.Generator().manual_seed(1))
    joint, vision = (ActionWrenchCritic(CriticConfig(model.config.width, model.config.horizon, read_wrench=r))
                     for r in (True, False))

    def outputs(critic: ActionWrenchCritic, inputs: dict, read_wrench: bool) -> torch.Tensor:
        h, _ = encode(model, inputs, 1, 0.0, torch.Generator().manual_seed(0), read_wrench)
        out = critic(h, proposal)
        return torch.cat([out.logits, out.wrench, out.intensity[:, None], out.progress[:, None],
                          out.success_logit[:, None]], -1)

    with torch.no_grad():
        assert torch.equal(outputs(vision, batch, False), outputs(vision, other, False))
        assert not torch.allclose(outputs(joint, batch, True), outputs(joint, other, True))
    transitions = _transitions()
    data = tensors(dataclasses.replace(transitions, representation=np.eye(4, model.config.width, dtype=np.float32)))
    vision_small = ActionWrenchCritic(CriticConfig(model.config.width, 2, read_wrench=False, width=8, atoms=5))
    _, parts = critic_loss(vision_small, vision_small, data, torch.arange(4), 0.9, 1.0, torch.Generator())
    assert "wrench" not in parts and "intensity" not in parts and {"progress", "success", "td"} <= set(parts)


def test_the_tag_survives_a_long_instruction_and_the_guided_vocabulary_keeps_every_id() -> None:
    vocabulary = guided_vocabulary(task_vocabulary())
    assert vocabulary[:-1] == task_vocabulary() and vocabulary[-1] == POSITIVE_TAG
    assert guided_vocabulary(vocabulary) == vocabulary
    tokenizer = Tokenizer(vocabulary)
    ids = tokenizer.encode(tagged("pick up the ram and install it"), 4)
    assert ids[-1] == vocabulary.index(POSITIVE_TAG) and list(ids[:3]) == tokenizer.ids("pick up the")


def test_a_sample_weight_scales_its_rows_and_not_the_normaliser() -> None:
    prediction, target = torch.ones(2, 3, 4), torch.zeros(2, 3, 4)
    mask = torch.ones(2, 3, dtype=torch.bool)
    assert masked_mse(prediction, target, mask).item() == pytest.approx(1.0)
    assert masked_mse(prediction, target, mask, torch.tensor([1.0, 3.0])).item() == pytest.approx(2.0)


def test_the_fine_tune_grows_the_vocabulary_by_the_tag_and_keeps_every_trained_row(tiny, tmp_path) -> None:
    dataset, start = tiny["dataset"], tiny["coarse"]
    ticks = {e["id"]: 200 for e in Manifest.load(dataset).built()}
    labels = SampleLabels({k: np.ones(n, bool) for k, n in ticks.items()},
                          {k: np.full(n, 2.0) for k, n in ticks.items()})
    config = dataclasses.replace(_tiny_configs().update)
    trainer = Trainer(update_train_config(start, config.train), dataset, tmp_path / "run", init=start, progress=False,
                      labels=labels)
    before = load_checkpoint(start)
    old = before.model_config["vocabulary"]
    assert trainer.model_config.vocabulary == (*old, POSITIVE_TAG)
    assert torch.equal(trainer.model.word_embedding.weight[: len(old)], before.state_dict["word_embedding.weight"])
    sample = trainer.train_set[0]
    assert sample["weight"].item() == 2.0 and POSITIVE_TAG in Tokenizer(trainer.model_config.vocabulary).decode(
        sample["instruction"].tolist())  # tag_probability 1: a positive frame is always tagged
    refined = trainer.run()
    half = Trainer(update_train_config(start, {**config.train, "tag_probability": 0.5}), dataset, tmp_path / "half",
                   init=start, progress=False, labels=labels).train_set
    torch.manual_seed(0)
    draws = [half[0] for _ in range(200)]
    tags = np.array([POSITIVE_TAG in Tokenizer(trainer.model_config.vocabulary).decode(d["instruction"].tolist())
                     for d in draws])
    weights = np.array([d["weight"].item() for d in draws])
    assert 0.35 < tags.mean() < 0.65 and np.all(weights[tags] == 2.0) and np.all(weights[~tags] == 4.0)
    # the untagged draws, half of them at twice the weight, give the unguided branch the frame at its own weight
    backend = make_backend("flow", BackendConfig(checkpoint=str(refined), guidance_scale=2.0))
    assert backend.guidance_scale == 2.0
    with pytest.raises(ValueError, match="positive tag"):
        make_backend("flow", BackendConfig(checkpoint=str(start), guidance_scale=1.0))
    with pytest.raises(ValueError, match="guidance_scale"):
        BackendConfig(guidance_scale=-1.0)


def _transitions(rows: int = 4) -> Transitions:
    z = np.zeros
    return Transitions(
        episode=z(rows, np.int64), tick=np.arange(rows) * 2, representation=np.eye(rows, 4, dtype=np.float32),
        proposed=np.random.default_rng(0).normal(size=(rows, 2, 16)).astype(np.float32),
        proposal_recorded=np.ones(rows, bool),
        proposals=z((rows, 1, 2, 16), np.float32), next_wrench=z((rows, 6), np.float32),
        next_wrench_valid=np.ones(rows, bool), reward=np.arange(rows, dtype=float), intensity=np.linspace(0, 1, rows),
        in_contact=np.array([False, False, True, True][:rows]), intervened=z(rows, bool), progress=z(rows),
        subgoal_reached=z(rows, bool), next_row=np.array([1, 2, 3, -1][:rows]),
        done=np.array([False, False, False, True][:rows]), episode_ids=np.array(["e0"]))


def test_the_critics_td_term_reads_the_recorded_proposal_not_a_regenerated_one_at_the_same_tick() -> None:
    transitions = _transitions()
    config = CriticTrainConfig(width=8, atoms=5, v_min=0.0, v_max=4.0)
    torch.manual_seed(0)
    critic = ActionWrenchCritic(config.critic_config(4, 2))
    rows = torch.tensor([3])  # terminal: the TD target is the reward alone

    def td(data: Transitions) -> float:
        return critic_loss(critic, critic, tensors(data), rows, 0.9, 0.0, torch.Generator())[1]["td"]

    base = td(transitions)
    own = dataclasses.replace(transitions, proposals=transitions.proposals + 5.0)
    recorded = dataclasses.replace(transitions, proposed=transitions.proposed + 1.0)
    assert td(own) == base and td(recorded) != base


def test_a_transitions_proposal_is_the_recorded_chunk_with_its_predicted_wrench_not_a_wrench_measured_later(
        tiny) -> None:
    checkpoint = load_checkpoint(tiny["coarse"])
    configs = _tiny_configs()
    transitions = build_transitions(tiny["dataset"], checkpoint, configs.reward, configs.credit, stride=2)
    recorded = transitions.proposal_recorded
    assert recorded.any() and not recorded.all()  # the synthetic chunks start at 0.5 s: earlier decisions regenerate
    samples = SampleDataset(tiny["dataset"], "all", images=False)
    starts = np.cumsum([0] + [len(e.timeline.accepted) for e in samples.episodes])
    for row in np.flatnonzero(recorded)[:12]:
        episode = samples.episodes[transitions.episode[row]]
        tick = int(transitions.tick[row])
        index = starts[transitions.episode[row]] + int(np.flatnonzero(episode.timeline.accepted == tick)[0])
        raw = samples.sample(int(index))
        chunk = absolute_chunk(raw["state"], checkpoint.normalizer.denormalize("relative_chunk",
                                                                               transitions.proposed[row]))
        stamp = -chunk[0, 9] - 100.0  # the chunk's predicted fz names its stamp
        time_s = float(episode.timeline.tick_time(tick))
        assert stamp <= time_s + 1e-6 and time_s - stamp < 0.1 + 1e-6  # the latest chunk decided by the tick
        np.testing.assert_allclose(chunk[0, 0], stamp + elapsed_rows(stamp, time_s) / 15.0, atol=1e-5)  # advanced
        assert abs(chunk[0, 9] - raw["target"][0, 9]) > 50.0  # not the measured wrench (fz -1 N)


def test_each_tick_takes_its_decisions_label_and_awr_weights_stay_bounded() -> None:
    transitions = _transitions()
    scores = np.array([0.0, 5.0, -1.0, 50.0])
    credit = sample_labels(transitions, scores, UpdateConfig(contact_weight=2.0), 0.5, {"e0": 8})
    assert credit.positive["e0"].tolist() == [False, False, True, True, False, False, True, True]  # one per regime
    assert np.allclose(credit.weight["e0"][::2], 1.0 + 2.0 * transitions.intensity)
    awr = sample_labels(transitions, scores, UpdateConfig(weighting="awr", awr_max_weight=10.0), 0.5, {"e0": 8})
    assert not awr.positive["e0"].any() and awr.weight["e0"].max() == 10.0 and awr.weight["e0"][0] == 1.0


def test_a_decision_earns_the_rewards_up_to_the_next_and_only_a_terminal_episode_ends_done() -> None:
    labels = EpisodeLabels(rewards=np.arange(7.0), intensity=np.zeros(7), in_contact=np.zeros(7, bool),
                           intervened=np.zeros(7, bool), terminal=False, progress=np.array([0, 0, .5, .5, .5, 1, 1]))
    rows = decision_rows(labels, np.arange(7), 3)
    assert rows["tick"].tolist() == [0, 3, 6] and rows["reward"].tolist() == [3.0, 12.0, 6.0]
    assert not rows["done"].any() and rows["subgoal_reached"].tolist() == [True, True, False]
    assert decision_rows(dataclasses.replace(labels, terminal=True), np.arange(7), 3)["done"].tolist() == [0, 0, 1]


@pytest.mark.parametrize("variant", VARIANTS)
def test_a_whole_round_on_synthetic_rollouts_refines_the_policy_and_resumes(tiny, tmp_path, variant) -> None:
    configs = _tiny_configs(variant)
    refined = refine_round(tmp_path / "round_0", [tiny["bags"]], tiny["coarse"], configs, progress=False)
    checkpoint = load_checkpoint(refined)
    assert checkpoint.provenance["step"] == 4 and POSITIVE_TAG in checkpoint.model_config["vocabulary"]
    summary = json.loads((tmp_path / "round_0" / "summary.json").read_text())
    assert summary["variant"] == variant and summary["transitions"]["episodes"] == 4
    assert summary["transitions"]["decisions"] > 40 and (tmp_path / "round_0" / "critic" / "critic_log.csv").is_file()
    critic = json.loads((tmp_path / "round_0" / "critic" / "critic.json").read_text())
    assert critic["read_wrench"] == (variant != "vision-critic")
    labels = SampleLabels.load(tmp_path / "round_0" / "labels.npz")
    positives = np.concatenate(list(labels.positive.values()))
    assert (positives.any() if variant != "awr" else not positives.any())
    assert summary["bottleneck"]["file"] == str(refined / "bottleneck.safetensors")  # fitted on the refined model
    width = load_checkpoint(refined).model_config["width"]
    actor_config = LocalActorConfig.load(REFINE_PARAMS.parent / "adapt" / "local_actor.yaml")
    assert load_frozen_bottleneck(refined, dataclasses.replace(actor_config, representation_width=width)) is not None
    stamp = (tmp_path / "round_0" / "critic" / "critic.safetensors").stat().st_mtime_ns
    assert refine_round(tmp_path / "round_0", [tiny["bags"]], tiny["coarse"], configs, progress=False) == refined
    assert (tmp_path / "round_0" / "critic" / "critic.safetensors").stat().st_mtime_ns == stamp  # resumed, not redone


@pytest.mark.parametrize("argv, message", [
    (["--policy", "scripted"], "not a learned policy"),
    (["--policy", "align", "--seed", "99990"], "reaches the evaluation seeds"),
])
def test_facet0_refine_refuses_a_bad_start_before_recording_anything(argv, message, tmp_path, capsys) -> None:
    code = facet0(["refine", "--task", "ram", "--episodes", "4", "--rounds", "3", *argv, "-o", str(tmp_path / "out")])
    assert code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
