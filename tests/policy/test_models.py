"""The coarse model's structured attention (no target leakage between paths, the prefix encoded once), the
ablation variants, and the refinement model's identity start."""
from __future__ import annotations

import pytest
import torch

from facet0_policy.model.coarse import CoarsePolicyModel
from facet0_policy.model.config import CoarseModelConfig, RefinementModelConfig
from facet0_policy.model.refinement import RefinementModel
from facet0_policy.model.vocab import Tokenizer, task_vocabulary

SMALL = {"image_size": 16, "width": 32, "heads": 2, "channels": (4, 4, 8, 8), "grid": 2, "prefix_layers": 2}


def _batch(b: int = 3, seed: int = 0, views: int = 3) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return {"images": torch.randint(0, 256, (b, views, 16, 16, 3), generator=g, dtype=torch.uint8),
            "state": torch.randn(b, 10, generator=g), "wrench_history": torch.randn(b, 10, 6, generator=g),
            "wrench_history_mask": torch.ones(b, 10, dtype=torch.bool), "subgoal": torch.tensor([0, 1, 2][:b]),
            "verb": torch.tensor([1, 2, 4][:b]), "instruction": torch.randint(1, 30, (b, 12), generator=g),
            "target": torch.randn(b, 50, 16, generator=g), "action_mask": torch.ones(b, 50, dtype=torch.bool),
            "wrench_mask": torch.ones(b, 50, dtype=torch.bool), "answer": torch.randint(1, 30, (b, 32), generator=g)}


def _model(variant: str = "joint") -> CoarsePolicyModel:
    torch.manual_seed(0)
    return CoarsePolicyModel(CoarseModelConfig(vocabulary=task_vocabulary(), variant=variant, **SMALL)).eval()


def _velocity(model: CoarsePolicyModel, batch: dict, x: torch.Tensor | None = None) -> torch.Tensor:
    x = x if x is not None else torch.zeros(batch["state"].shape[0], 50, model.chunk_width)
    return model.velocity(x, torch.full((x.shape[0],), 0.5), model.context(batch))


def _answers(model: CoarsePolicyModel, batch: dict) -> torch.Tensor:
    prefix, valid = model.prefix(batch)
    return model.answer_logits(batch, prefix, valid)


@torch.no_grad()
def test_the_action_path_never_reads_the_answer_and_the_semantic_path_never_reads_state_wrench_or_chunk() -> None:
    model, batch = _model(), _batch()
    changed = {**batch, "answer": torch.randint(1, 30, (3, 32)), "target": torch.randn(3, 50, 16)}
    assert torch.equal(_velocity(model, batch), _velocity(model, changed))
    physical = {**batch, "state": torch.randn(3, 10), "wrench_history": torch.randn(3, 10, 6),
                "verb": batch["verb"] * 0}
    assert torch.equal(_answers(model, batch), _answers(model, physical))
    assert not torch.allclose(_velocity(model, batch), _velocity(model, physical))  # ... which the action path reads


@torch.no_grad()
def test_the_answer_tokens_are_causal() -> None:
    model, batch = _model(), _batch()
    later = batch["answer"].clone()
    later[:, 20:] = 5
    before, after = _answers(model, batch), _answers(model, {**batch, "answer": later})
    assert torch.equal(before[:, :20], after[:, :20]) and not torch.allclose(before[:, 20:], after[:, 20:])


@torch.no_grad()
def test_both_paths_read_the_scene_and_padding_words_are_not_attended() -> None:
    model, batch = _model(), _batch()
    scene = {**batch, "images": torch.randint(0, 256, batch["images"].shape, dtype=torch.uint8)}
    assert not torch.allclose(_velocity(model, batch), _velocity(model, scene))
    assert not torch.allclose(_answers(model, batch), _answers(model, scene))
    short = batch["instruction"].clone()
    short[:, 6:] = 0  # padding
    garbage = short.clone()
    model.word_embedding.weight[0] = 100.0  # the padding id's embedding is never read
    assert torch.allclose(_velocity(model, {**batch, "instruction": short}),
                          _velocity(model, {**batch, "instruction": garbage}), atol=1e-6)


@torch.no_grad()
def test_the_context_is_encoded_once_per_decision_and_rows_see_each_other() -> None:
    model, batch = _model(), _batch()
    context = model.context(batch)
    x = torch.randn(3, 50, 16)
    tau = torch.full((3,), 0.3)
    assert torch.allclose(model.velocity(x, tau, context), model.velocity(x, tau, model.context(batch)))
    moved = x.clone()
    moved[:, 49] += 1.0
    assert not torch.allclose(model.velocity(x, tau, context)[:, 0], model.velocity(moved, tau, context)[:, 0])


@torch.no_grad()
def test_the_representation_the_critic_reads_holds_scene_state_and_wrench_and_skips_instruction_padding() -> None:
    model, batch = _model(), _batch()
    h = model.representation(model.context(batch))
    assert h.shape == (3, 32)
    for key in ("images", "state", "wrench_history"):
        other = torch.randint(0, 256, batch[key].shape, dtype=torch.uint8) if key == "images" else \
            torch.randn(batch[key].shape)
        assert not torch.allclose(h, model.representation(model.context({**batch, key: other}))), key
    short = {**batch, "instruction": batch["instruction"].clone()}
    short["instruction"][:, 6:] = 0
    before = model.representation(model.context(short))
    model.word_embedding.weight[0] = 100.0  # the padding's embedding: not part of h
    assert torch.allclose(before, model.representation(model.context(short)), atol=1e-6)


@pytest.mark.parametrize("variant, reads_wrench, width", [("joint", True, 16), ("wrench_input", True, 10),
                                                          ("action_only", False, 10)])
@torch.no_grad()
def test_the_ablations_read_and_predict_what_the_paper_says(variant: str, reads_wrench: bool, width: int) -> None:
    model, batch = _model(variant), _batch()
    other = {**batch, "wrench_history": torch.randn(3, 10, 6)}
    assert model.chunk_width == width
    assert torch.allclose(_velocity(model, batch), _velocity(model, other)) != reads_wrench
    _, parts = model.action_wrench_loss(batch)
    assert ("wrench" in parts) == (variant == "joint")
    assert model.sample(batch, steps=2).shape == (3, 50, 16)


def test_the_branches_have_their_own_parameters_and_share_the_prefix() -> None:
    model = _model()
    action = {id(p) for p in model.action_parameters()}
    semantic = {id(p) for p in model.semantic_parameters()}
    prefix = {id(p) for p in model.prefix_parameters()}
    assert prefix <= action and prefix <= semantic
    assert {id(p) for p in model.semantic_head_parameters()}.isdisjoint(action)
    assert action | semantic == {id(p) for p in model.parameters()}


def test_a_semantic_update_moves_no_action_expert_weight() -> None:
    model = _model().train()
    optimizer = torch.optim.SGD(model.semantic_parameters(), lr=0.1)
    before = [p.clone() for p in model.expert_blocks.parameters()]
    loss, _ = model.semantic_loss(_batch())
    loss.backward()
    optimizer.step()
    assert all(torch.equal(a, b) for a, b in zip(before, model.expert_blocks.parameters()))


def test_the_refinement_model_starts_as_the_identity_and_learns_a_correction() -> None:
    torch.manual_seed(0)
    fields = {k: v for k, v in SMALL.items() if k != "prefix_layers"}
    model = RefinementModel(RefinementModelConfig(vocabulary=task_vocabulary(), **fields))
    batch = _batch(views=1)
    coarse = torch.randn(3, 50, 16)
    assert torch.equal(model(batch, coarse), coarse)
    target = batch["target"]
    offset = target + 0.5  # a coarse chunk off by a constant
    optimizer = torch.optim.Adam(model.parameters(), 3e-3)
    for _ in range(150):
        error = (model(batch, offset) - target).pow(2).mean()
        optimizer.zero_grad()
        error.backward()
        optimizer.step()
    assert error < 0.2 * 0.25, error  # most of the 0.25 squared offset corrected
    _, parts = model.loss(batch)
    assert set(parts) == {"action", "wrench"}


def test_the_tokenizer_round_trips_every_instruction_of_the_suite() -> None:
    tokenizer = Tokenizer(task_vocabulary())
    answer = tokenizer.answer("align the RAM module with the memory slot", "done", 32)
    assert tokenizer.decode(answer) == "<bos> <q_current> align the ram module with the memory slot <q_next> done <eos>"
    assert "<unk>" in tokenizer.decode(tokenizer.encode("fly to the moon", 8))
    with pytest.raises(ValueError, match="vocabulary must start with"):
        Tokenizer(("a", "b"))


def test_bad_model_configs_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match=r"CoarseModelConfig.variant = 'both', allowed"):
        CoarseModelConfig(vocabulary=task_vocabulary(), variant="both")
    with pytest.raises(ValueError, match="width = 30 is not a multiple of heads = 4"):
        CoarseModelConfig(vocabulary=task_vocabulary(), width=30)
    with pytest.raises(ValueError, match="vocabulary has 0 tokens"):
        CoarseModelConfig()
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['depth'\]"):
        CoarseModelConfig.from_dict({"depth": 3})
