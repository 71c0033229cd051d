"""Bounded local policy adaptation (the paper's "Local Policy Adaptation" and its appendix): the FACET bottleneck,
the local actor and its TD3 twin critics.

- :class:`FacetBottleneck` E_z: a reconstruction bottleneck trained on the frozen representation h^c; its code is the
  FACET token z_t, what the actor reads of the scene (no gradient reaches the backbone).
- :class:`LocalActor` f_eta: four modality projections, each LN(W x) in 256-D (z_t, the kinematic state [x, g], the
  measured wrench w_t, the frozen policy's reference action a~_t), concatenated to 1024-D, a shared MLP, a 7-D
  action head squashed by tanh into the task box [a_min, a_max] and a 6-D next-wrench head (never commanded).
- :class:`TwinCritic` Q_xi1, Q_xi2 on (e_t, a_t), e_t = [z_t; x_t, g_t; w_t; a~_t] the actor's input (Algorithm 2 of
  the paper; the projections are the actor's own) and a_t the applied (safety-filtered) action only.
- :func:`td3_losses`: the critics' one-step TD target from the target actor and the smaller target critic, and
  the actor's loss -Q_1(e, pi(e)) + lambda_BC |M (a - a_human)|^2 (successful interventions) + lambda_pred L_w.

Actions are 7-D absolute targets [x y z rx ry rz opening]; inside the actor they are normalised to the box,
a_bar = 2 (a - a_min) / (a_max - a_min) - 1 in [-1, 1].
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from facet0_policy.fields import check_range, load_yaml_config

ACTION_DIM, WRENCH_DIM, STATE_DIM = 7, 6, 7  # the executable target, the wrist wrench, [x (6), g (1)]


@dataclass(frozen=True)
class LocalActorConfig:
    """The sizes and the TD3 settings (``params/adapt/local_actor.yaml``).

    Args:
        representation_width: D of h^c (the coarse model's width), [1, 4096].
        facet_width: the FACET token's width, [1, 1024]; embedding_width: each modality's (256 in the paper).
        hidden: the shared MLP's width, [1, 4096] (sized so the actor is ~6.6 % of the deployed policy).
        gamma, tau: TD3's discount and Polyak rate; policy_noise, noise_clip: target smoothing (normalised units);
        policy_delay: critic updates per actor update; lambda_bc, lambda_pred: the actor loss's weights.
    """

    representation_width: int = 128
    facet_width: int = 32
    embedding_width: int = 256
    hidden: int = 108
    critic_hidden: int = 256
    gamma: float = 0.98
    tau: float = 0.005
    policy_noise: float = 0.1
    noise_clip: float = 0.25
    policy_delay: int = 2
    lambda_bc: float = 2.5
    lambda_pred: float = 0.1
    lr: float = 3e-4

    def __post_init__(self) -> None:
        for name, low, high in (("representation_width", 1, 4096), ("facet_width", 1, 1024),
                                ("embedding_width", 1, 4096), ("hidden", 1, 4096), ("critic_hidden", 1, 4096),
                                ("policy_delay", 1, 100)):
            check_range("LocalActorConfig", name, getattr(self, name), low, high, integral=True)
        for name, low, high in (("gamma", 0.0, 1.0), ("tau", 1e-6, 1.0), ("policy_noise", 0.0, 2.0),
                                ("noise_clip", 0.0, 2.0), ("lambda_bc", 0.0, 1e3), ("lambda_pred", 0.0, 1e3),
                                ("lr", 1e-8, 1.0)):
            check_range("LocalActorConfig", name, getattr(self, name), low, high)

    @classmethod
    def load(cls, path: Path) -> LocalActorConfig:
        return load_yaml_config(cls, path)


class FacetBottleneck(nn.Module):
    """E_z: h^c -> z (the FACET token) and back; trained by reconstruction on task data, then frozen."""

    def __init__(self, representation_width: int, facet_width: int) -> None:
        super().__init__()
        middle = max(facet_width, representation_width // 2)
        self.encoder = nn.Sequential(nn.LayerNorm(representation_width), nn.Linear(representation_width, middle),
                                     nn.GELU(), nn.Linear(middle, facet_width))
        self.decoder = nn.Sequential(nn.Linear(facet_width, middle), nn.GELU(), nn.Linear(middle, representation_width))

    def forward(self, representation: Tensor) -> Tensor:
        """z_t: (B, facet_width)."""
        return self.encoder(representation)

    def reconstruction_loss(self, representation: Tensor) -> Tensor:
        return F.mse_loss(self.decoder(self.encoder(representation)), F.layer_norm(representation,
                                                                                     representation.shape[-1:]))


def _projection(width_in: int, width_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width_in, width_out), nn.LayerNorm(width_out))


@dataclass
class ActorInput:
    """What the actor reads at one decision (batched): e_t before the projections."""

    facet: Tensor  # (B, facet_width) z_t
    state: Tensor  # (B, 7) [x, g], normalised
    wrench: Tensor  # (B, 6) w_t, normalised
    reference: Tensor  # (B, 7) a~_t, normalised to the box

    def concatenated(self) -> Tensor:
        """e_t = [z_t; x_t, g_t; w_t; a~_t]: (B, facet_width + 20), what the twin critics read."""
        return torch.cat([self.facet, self.state, self.wrench, self.reference], -1)


class LocalActor(nn.Module):
    """f_eta (see the module docstring). The deployed part: projections, trunk and both heads."""

    def __init__(self, config: LocalActorConfig) -> None:
        super().__init__()
        width = config.embedding_width
        self.config = config
        self.facet_in = _projection(config.facet_width, width)
        self.state_in = _projection(STATE_DIM, width)
        self.wrench_in = _projection(WRENCH_DIM, width)
        self.reference_in = _projection(ACTION_DIM, width)
        self.trunk = nn.Sequential(nn.Linear(4 * width, config.hidden), nn.GELU(),
                                   nn.Linear(config.hidden, config.hidden), nn.GELU())
        self.action_head = nn.Linear(config.hidden, ACTION_DIM)
        self.wrench_head = nn.Linear(config.hidden, WRENCH_DIM)

    def features(self, inputs: ActorInput) -> Tensor:
        """(B, 1024), the four modality embeddings concatenated."""
        return torch.cat([self.facet_in(inputs.facet), self.state_in(inputs.state), self.wrench_in(inputs.wrench),
                          self.reference_in(inputs.reference)], -1)

    def forward(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """(a_bar in (-1, 1)^7: the action normalised to the box, w_hat_{t+1} (B, 6)) from the embeddings."""
        trunk = self.trunk(features)
        return torch.tanh(self.action_head(trunk)), self.wrench_head(trunk)


class TwinCritic(nn.Module):
    """Q_xi1, Q_xi2 over (e_t, a_bar_t): the executable action only (the wrench head is not an action)."""

    def __init__(self, config: LocalActorConfig) -> None:
        super().__init__()
        width = config.facet_width + STATE_DIM + WRENCH_DIM + ACTION_DIM + ACTION_DIM

        def q() -> nn.Sequential:
            return nn.Sequential(nn.Linear(width, config.critic_hidden), nn.GELU(),
                                 nn.Linear(config.critic_hidden, config.critic_hidden), nn.GELU(),
                                 nn.Linear(config.critic_hidden, 1))
        self.q1, self.q2 = q(), q()

    def forward(self, inputs: ActorInput, action: Tensor) -> tuple[Tensor, Tensor]:
        x = torch.cat([inputs.concatenated(), action], -1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)


def to_box(action_bar: Tensor, a_min: Tensor, a_max: Tensor) -> Tensor:
    """a = a_min + (a_bar + 1) / 2 (a_max - a_min): the normalised action in the task box, absolute."""
    return a_min + 0.5 * (action_bar + 1.0) * (a_max - a_min)


def from_box(action: Tensor, a_min: Tensor, a_max: Tensor) -> Tensor:
    """a_bar in [-1, 1] of an absolute action (clipped into the box first: an applied target may sit outside it)."""
    return (2.0 * (torch.minimum(torch.maximum(action, a_min), a_max) - a_min) / (a_max - a_min) - 1.0)


@dataclass
class Batch:
    """A replay batch: features e_t and e_{t+1} (the actor's, computed with its current projections), the applied
    action (normalised to the box), r_t, d_t, the measured w_{t+1}; and the BC part."""

    inputs: ActorInput
    next_inputs: ActorInput
    applied: Tensor  # (B, 7) the safety-filtered action that ran, normalised
    reward: Tensor  # (B,)
    done: Tensor  # (B,) bool
    next_wrench: Tensor  # (B, 6) normalised
    bc_inputs: ActorInput | None = None  # successful intervention samples
    bc_action: Tensor | None = None  # (Bc, 7) the supervisor's action, normalised
    bc_mask: Tensor | None = None  # (7,) M_T: the task's action dimensions


def critic_loss(critic: TwinCritic, target_actor: LocalActor, target_critic: TwinCritic, batch: Batch,
                config: LocalActorConfig, generator: torch.Generator | None = None) -> Tensor:
    """sum_i E[(Q_i(e_t, a_t) - q_hat)^2], a_t the applied action; q_hat from the target actor (smoothed) and
    the smaller target critic."""
    with torch.no_grad():
        next_action, _ = target_actor(target_actor.features(batch.next_inputs))
        noise = (torch.randn(next_action.shape, generator=generator) * config.policy_noise).clamp(
            -config.noise_clip, config.noise_clip)
        next_action = (next_action + noise).clamp(-1.0, 1.0)
        q1, q2 = target_critic(batch.next_inputs, next_action)
        target = batch.reward + config.gamma * (1.0 - batch.done.float()) * torch.minimum(q1, q2)
    c1, c2 = critic(batch.inputs, batch.applied)
    return F.mse_loss(c1, target) + F.mse_loss(c2, target)


def actor_loss(actor: LocalActor, critic: TwinCritic, batch: Batch, config: LocalActorConfig
               ) -> tuple[Tensor, dict[str, float]]:
    """-E[Q_1(e, pi(e))] + lambda_BC E_BC[|M (a_bar - a_bar_human)|^2] + lambda_pred E[|w_hat - w_{t+1}|^2]."""
    action, wrench = actor(actor.features(batch.inputs))
    q, _ = critic(batch.inputs, action)
    parts: dict[str, Any] = {"q": -q.mean(), "pred": config.lambda_pred * F.mse_loss(wrench, batch.next_wrench)}
    if batch.bc_inputs is not None and batch.bc_action is not None and len(batch.bc_action):
        bc_action, _ = actor(actor.features(batch.bc_inputs))
        mask = batch.bc_mask if batch.bc_mask is not None else torch.ones(ACTION_DIM)
        parts["bc"] = config.lambda_bc * ((bc_action - batch.bc_action) * mask).pow(2).sum(-1).mean()
    loss = sum(parts.values())
    return loss, {k: float(v.detach()) for k, v in parts.items()}


def polyak(source: nn.Module, target: nn.Module, tau: float) -> None:
    with torch.no_grad():
        for mine, theirs in zip(source.parameters(), target.parameters()):
            theirs.lerp_(mine, tau)


def parameter_count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
