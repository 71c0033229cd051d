"""The TD3 learner of the local actor: twin critics and target networks, delayed actor updates, Polyak targets.

Only the actor is deployed; the critics and both target networks live for training only (they do not count in the
trained-parameter fraction, :func:`trained_fraction`).
"""
from __future__ import annotations

import copy
from collections.abc import Sequence

import torch
from torch import nn

from facet0_policy.adapt.actor import (
    Batch,
    LocalActor,
    LocalActorConfig,
    TwinCritic,
    actor_loss,
    critic_loss,
    parameter_count,
    polyak,
)


class LocalAdaptation:
    """The actor, its twin critics, their targets and optimisers.

    Args:
        config: sizes and TD3 settings.
        seed: initialisation and target-noise seed.
    """

    def __init__(self, config: LocalActorConfig, seed: int = 0) -> None:
        torch.manual_seed(seed)
        self.config = config
        self.actor, self.critic = LocalActor(config), TwinCritic(config)
        self.target_actor = copy.deepcopy(self.actor).requires_grad_(False)
        self.target_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_optimiser = torch.optim.Adam(self.actor.parameters(), lr=config.lr)
        self.critic_optimiser = torch.optim.Adam(self.critic.parameters(), lr=config.lr)
        self.generator = torch.Generator().manual_seed(seed)
        self.updates = 0

    def update(self, batch: Batch) -> dict[str, float]:
        """One critic update; every ``policy_delay``-th, an actor update and the targets' Polyak step."""
        loss = critic_loss(self.critic, self.target_actor, self.target_critic, batch, self.config, self.generator)
        self.critic_optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_optimiser.step()
        parts = {"critic": float(loss.detach())}
        self.updates += 1
        if self.updates % self.config.policy_delay == 0:
            loss, actor_parts = actor_loss(self.actor, self.critic, batch, self.config)
            self.actor_optimiser.zero_grad(set_to_none=True)
            loss.backward()
            self.actor_optimiser.step()
            polyak(self.actor, self.target_actor, self.config.tau)
            polyak(self.critic, self.target_critic, self.config.tau)
            parts.update(actor_parts)
        return parts


def trained_fraction(trained: Sequence[nn.Module], frozen: Sequence[nn.Module | int]) -> float:
    """What adaptation trains over what the adapted policy deploys: the parameters of ``trained`` (the local actor and
    the bottleneck E_z, fitted in each adaptation run) over those plus ``frozen``'s (modules or parameter counts:
    the coarse model). The refinement expert the actor replaces is not deployed, so it counts in neither."""
    learned = sum(parameter_count(m) for m in trained)
    kept = sum(m if isinstance(m, int) else parameter_count(m) for m in frozen)
    return learned / (learned + kept)
