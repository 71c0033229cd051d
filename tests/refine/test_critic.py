"""The distributional Action–Wrench critic: the C51 projection, a bimodal return it keeps apart, TD bootstrapping,
and the action-only baseline that does not read the wrench columns."""
from __future__ import annotations

import copy

import pytest
import torch

from facet0_policy.refine.critic import (
    ACTION_COLUMNS,
    ActionWrenchCritic,
    CriticConfig,
    distributional_td_loss,
    project_distribution,
)


def test_the_projection_keeps_the_mass_moves_the_mean_and_clips_at_the_support() -> None:
    support = torch.linspace(-1.0, 11.0, 25)
    probs = torch.softmax(torch.randn(4, 25, generator=torch.Generator().manual_seed(0)), -1)
    rewards, discounts = torch.tensor([0.3, 1.0, -0.2, 0.0]), torch.tensor([0.5, 0.9, 0.0, 0.7])
    projected = project_distribution(probs, rewards, discounts, support)
    assert torch.allclose(projected.sum(-1), torch.ones(4))
    # inside the support the projection is exact in the mean
    shifted = rewards[:, None] + discounts[:, None] * support
    inside = shifted.clamp(-1, 11) == shifted
    for i in range(4):
        if inside[i].all():
            assert projected[i] @ support == pytest.approx(float(rewards[i] + discounts[i] * (probs[i] @ support)),
                                                          abs=1e-5)
    clipped = project_distribution(probs[:1], torch.tensor([100.0]), torch.tensor([0.0]), support)
    assert clipped[0, -1] == pytest.approx(1.0)


def _train(critic: ActionWrenchCritic, draw, steps: int, gamma: float, sync_every: int = 25) -> None:
    optimiser = torch.optim.Adam(critic.parameters(), lr=3e-3)
    target = copy.deepcopy(critic)
    for step in range(steps):
        loss = distributional_td_loss(critic, target, *draw(), gamma=gamma)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        if step % sync_every == 0:
            target.load_state_dict(critic.state_dict())


def test_a_return_that_splits_into_success_and_failure_keeps_both_modes() -> None:
    torch.manual_seed(0)
    config = CriticConfig(representation_width=2, horizon=2, width=32, atoms=25, v_min=-1.0, v_max=11.0)
    critic = ActionWrenchCritic(config)
    h = torch.eye(2)
    proposal = torch.zeros(64, 2, 16)

    def draw():
        which = torch.randint(0, 2, (64,))  # state 0: success (10) or failure (0) by a coin; state 1: always 4
        rewards = torch.where(which == 0, 10.0 * torch.randint(0, 2, (64,)).float(), torch.full((64,), 4.0))
        return h[which], proposal, rewards, torch.ones(64, dtype=torch.bool), h[which], proposal

    _train(critic, draw, 800, gamma=0.9)
    with torch.no_grad():
        probs = torch.softmax(critic(h, proposal[:2]).logits, -1)
        q = critic.q(h, proposal[:2])
    support = critic.support
    assert q[0] == pytest.approx(5.0, abs=0.6) and q[1] == pytest.approx(4.0, abs=0.4)
    assert probs[0, support < 2].sum() > 0.35 and probs[0, support > 8].sum() > 0.35  # both modes, not their mean
    assert probs[0, (support > 3) & (support < 7)].sum() < 0.15
    assert probs[1, (support - 4).abs() < 1.0].sum() > 0.8


def test_td_bootstraps_through_a_non_terminal_step_and_stops_at_a_terminal_one() -> None:
    torch.manual_seed(1)
    config = CriticConfig(representation_width=2, horizon=2, width=32, atoms=41, v_min=-1.0, v_max=4.0)
    critic = ActionWrenchCritic(config)
    h0, h1 = torch.tensor([[1.0, 0.0]]), torch.tensor([[0.0, 1.0]])
    proposal = torch.zeros(32, 2, 16)

    def draw():  # s0 -(r=1)-> s1 -(r=2, terminal)
        first = torch.arange(32) % 2 == 0
        h = torch.where(first[:, None], h0, h1)
        return (h, proposal, torch.where(first, 1.0, 2.0), ~first, torch.where(first[:, None], h1, h1), proposal)

    _train(critic, draw, 600, gamma=0.5)
    with torch.no_grad():
        q0, q1 = critic.q(h0, proposal[:1]), critic.q(h1, proposal[:1])
    assert q1.item() == pytest.approx(2.0, abs=0.15) and q0.item() == pytest.approx(1.0 + 0.5 * 2.0, abs=0.2)


def test_the_baseline_critic_does_not_read_the_wrench_columns_and_the_value_averages_the_proposals() -> None:
    torch.manual_seed(2)
    h = torch.randn(3, 8)
    proposal = torch.randn(3, 5, 16)
    other_wrench = proposal.clone()
    other_wrench[..., ACTION_COLUMNS:] += 1.0
    joint, vision = (ActionWrenchCritic(CriticConfig(8, horizon=5, width=16, read_wrench=r)) for r in (True, False))
    with torch.no_grad():
        assert not torch.allclose(joint.q(h, proposal), joint.q(h, other_wrench))
        assert torch.allclose(vision.q(h, proposal), vision.q(h, other_wrench))
        proposals = torch.stack([proposal, other_wrench], 1)  # (B, K = 2, H, 16)
        expected = (joint.q(h, proposal) + joint.q(h, other_wrench)) / 2
        assert torch.allclose(joint.value(h, proposals), expected, atol=1e-6)
        out = joint(h, proposal)
    assert out.wrench.shape == (3, 6) and ((out.intensity >= 0) & (out.intensity <= 1)).all()
    with pytest.raises(ValueError, match="atoms = 1"):
        CriticConfig(8, atoms=1)
