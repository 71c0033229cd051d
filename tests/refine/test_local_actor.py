"""The bounded local actor: its output never leaves the task box, its critics regress on the applied action, TD3
finds the best action of a one-step problem, and the deployed actor is about 6.6 % of the deployed policy."""
from __future__ import annotations

import dataclasses

import pytest
import torch

from facet0_policy.adapt.actor import (
    ACTION_DIM,
    ActorInput,
    Batch,
    FacetBottleneck,
    LocalActor,
    LocalActorConfig,
    from_box,
    parameter_count,
    to_box,
)
from facet0_policy.adapt.td3 import LocalAdaptation, trained_fraction
from facet0_policy.checkpoint import load_checkpoint
from facet0_policy.presets import checkpoints_dir
from msg_schemas.share import params_dir

SMALL = LocalActorConfig(representation_width=8, facet_width=4, embedding_width=16, hidden=32, critic_hidden=64,
                         lr=1e-3)


def _inputs(b: int, scale: float = 1.0, seed: int = 0) -> ActorInput:
    g = torch.Generator().manual_seed(seed)
    return ActorInput(*(scale * torch.randn(b, n, generator=g) for n in (4, 7, 6, 7)))


def test_the_tanh_box_is_never_left_even_for_wild_inputs() -> None:
    torch.manual_seed(0)
    actor = LocalActor(SMALL)
    with torch.no_grad():
        for p in actor.action_head.parameters():
            p.mul_(1e3)  # saturate the head: the bound must still hold
        action, wrench = actor(actor.features(_inputs(256, scale=1e4)))
    a_min = torch.tensor([0.3, -0.2, 0.0, -3.2, -0.5, -0.5, 0.0])
    a_max = torch.tensor([0.5, 0.2, 0.3, 3.2, 0.5, 0.5, 1.0])
    absolute = to_box(action, a_min, a_max)
    assert ((absolute >= a_min) & (absolute <= a_max)).all() and wrench.shape == (256, 6)
    assert torch.allclose(from_box(absolute, a_min, a_max), action, atol=1e-5)
    assert (from_box(a_max + 1.0, a_min, a_max) == 1.0).all()  # an applied target outside the box: clipped


def test_the_critics_regress_on_the_applied_action_not_the_actors_proposal() -> None:
    """The safety operator moved every action: replay holds the applied one, and Q learns the reward of that."""
    learner = LocalAdaptation(SMALL, seed=1)
    g = torch.Generator().manual_seed(1)
    inputs = _inputs(64)
    for _ in range(400):
        applied = (torch.rand(64, ACTION_DIM, generator=g) * 2.0 - 1.0).clamp(-0.5, 0.5)  # the filter's clip
        learner.update(Batch(inputs, inputs, applied, 4.0 * applied[:, 0], torch.ones(64, dtype=torch.bool),
                             torch.zeros(64, 6)))
    applied = torch.linspace(-0.5, 0.5, 64)[:, None] * torch.ones(1, ACTION_DIM)
    with torch.no_grad():
        q1, _ = learner.critic(inputs, applied)
        proposal, _ = learner.actor(learner.actor.features(inputs))
        q_proposal, _ = learner.critic(inputs, proposal)
    assert torch.corrcoef(torch.stack([q1, applied[:, 0]]))[0, 1] > 0.95
    assert (q1[-1] - q1[0]).item() == pytest.approx(4.0, abs=1.0)
    assert not torch.allclose(q1, q_proposal, atol=0.1)  # Q of what ran, not of what the actor proposes


def test_td3_finds_the_best_action_of_a_one_step_problem() -> None:
    goal = torch.tensor([0.5, -0.3, 0.2, 0.0, 0.0, 0.0, 0.8])
    learner = LocalAdaptation(SMALL, seed=0)
    g = torch.Generator().manual_seed(0)
    for _ in range(2500):
        inputs = _inputs(64, seed=int(torch.randint(0, 10**6, (1,), generator=g)))
        applied = (torch.rand(64, ACTION_DIM, generator=g) * 2.0 - 1.0)
        reward = -(applied - goal).pow(2).sum(-1)
        learner.update(Batch(inputs, inputs, applied, reward, torch.ones(64, dtype=torch.bool), torch.zeros(64, 6)))
    with torch.no_grad():
        action, _ = learner.actor(learner.actor.features(_inputs(16, seed=99)))
    assert (action.mean(0) - goal).abs().max() < 0.25, action.mean(0)


def test_successful_interventions_anchor_the_actor_on_the_tasks_dimensions_only() -> None:
    config = dataclasses.replace(SMALL, lambda_bc=10.0)
    learner = LocalAdaptation(config, seed=2)
    human = torch.tensor([0.3, -0.6, 0.1, 0.0, 0.2, 0.0, -0.4])
    mask = torch.tensor([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0])  # rotation not in the task's action space
    inputs = _inputs(64)
    for _ in range(600):
        learner.update(Batch(inputs, inputs, torch.zeros(64, ACTION_DIM), torch.zeros(64),
                             torch.ones(64, dtype=torch.bool), torch.zeros(64, 6), bc_inputs=inputs,
                             bc_action=human.expand(64, -1), bc_mask=mask))
    with torch.no_grad():
        action, _ = learner.actor(learner.actor.features(inputs))
    error = (action.mean(0) - human).abs()
    assert error[mask.bool()].max() < 0.1, action.mean(0)


def test_the_bottleneck_reconstructs_and_the_shipped_sizes_give_the_papers_fraction() -> None:
    torch.manual_seed(0)
    bottleneck = FacetBottleneck(8, 4)
    h = torch.randn(256, 8) @ torch.randn(8, 8) * 0.1  # a low-rank-ish signal
    optimiser = torch.optim.Adam(bottleneck.parameters(), lr=3e-3)
    first = float(bottleneck.reconstruction_loss(h))
    for _ in range(300):
        loss = bottleneck.reconstruction_loss(h)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert float(loss) < 0.5 * first and bottleneck(h).shape == (256, 4)
    config = LocalActorConfig.load(params_dir() / "adapt" / "local_actor.yaml")
    coarse = sum(v.numel() for v in load_checkpoint(checkpoints_dir() / "align_coarse").state_dict.values())
    actor, deployed_bottleneck = LocalActor(config), FacetBottleneck(config.representation_width, config.facet_width)
    learned = parameter_count(actor) + parameter_count(deployed_bottleneck)
    fraction = trained_fraction([actor, deployed_bottleneck], [coarse])
    assert fraction == pytest.approx(learned / (learned + coarse))  # the replaced refinement expert counts nowhere
    assert 0.06 <= fraction <= 0.07, fraction  # the paper trains 6.6 %
