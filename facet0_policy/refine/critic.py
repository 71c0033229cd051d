"""The distributional Action–Wrench critic Z_psi(h, Y) (the paper's "Interaction Valuation" and its appendix).

Z_psi reads the semantic–contact representation h of an observation and a whole proposal Y = [A | W_hat] (the
action chunk and the wrench it is expected to cause, as the coarse policy generates it: the normalised relative
chunk, H x 16, the seven action columns in their continuous form of ten and the six wrench columns) and
predicts the distribution of the return of executing it, as a categorical distribution over fixed atoms (C51,
Bellemare et al. 2017); its mean is Q_psi = E[Z_psi], and V_psi(h) is the mean of Q over the policy's own
proposals. Four auxiliary heads share the trunk: the near-future wrench, the contact intensity c_t, the chain's
progress and a success-ranking logit, so that observations that agree on progress but disagree on contact are
apart in the trunk.
``read_wrench=False`` is the baseline critic that sees the action columns only (vision and state).

Training is distributional TD on stored rollouts (:func:`distributional_td_loss`): the target
r + gamma (1 - d) Z_target(h', Y') is projected onto the atoms (:func:`project_distribution`).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from facet0_policy.model.config import ACTION_WIDTH, RELATIVE_WIDTH
from facet0_policy.model.layers import mlp

ACTION_COLUMNS, PROPOSAL_COLUMNS = ACTION_WIDTH, RELATIVE_WIDTH


@dataclass(frozen=True)
class CriticConfig:
    """The critic's size and support.

    Args:
        representation_width: D of the representation h (the coarse model's width).
        horizon: H, rows of a proposal.
        read_wrench: read the proposal's six wrench columns (False: the action-only baseline critic).
        width: the trunk's width.
        atoms: atoms of the return distribution (>= 2).
        v_min, v_max: the support's ends (returns beyond them land on the end atoms).
        input_clip: a proposal's normalised columns are clipped to +- this many standard deviations (a third of a
            rollout's action rows lay beyond 5: a failing policy's chunks, far from the data's range).
    """

    representation_width: int
    horizon: int = 50
    read_wrench: bool = True
    width: int = 256
    atoms: int = 51
    v_min: float = -5.0
    v_max: float = 15.0
    input_clip: float = 5.0

    def __post_init__(self) -> None:
        if self.atoms < 2 or not self.v_max > self.v_min:
            raise ValueError(f"CriticConfig: atoms = {self.atoms} (>= 2) over [{self.v_min}, {self.v_max}] "
                             "(v_max > v_min)")
        if not self.input_clip > 0.0:
            raise ValueError(f"CriticConfig: input_clip = {self.input_clip}, allowed > 0")
        if min(self.representation_width, self.horizon, self.width) < 1:
            raise ValueError(f"CriticConfig: widths and horizon must be positive ({self})")

    @property
    def columns(self) -> int:
        return PROPOSAL_COLUMNS if self.read_wrench else ACTION_COLUMNS


@dataclass
class CriticOutput:
    """One evaluation of (h, Y): the return distribution's logits and the four auxiliary predictions."""

    logits: Tensor  # (B, atoms)
    wrench: Tensor  # (B, 6) the near-future wrench, in the proposal's (normalised) units
    intensity: Tensor  # (B,) c_t in [0, 1]
    progress: Tensor  # (B,) within-contact progress in [0, 1]
    success_logit: Tensor  # (B,) ranks successful rollouts' frames above failed ones'


class ActionWrenchCritic(nn.Module):
    """Z_psi(h, Y) with its auxiliary heads (see the module docstring)."""

    def __init__(self, config: CriticConfig) -> None:
        super().__init__()
        self.config = config
        width = config.width
        self.representation_in = mlp(config.representation_width, width, width)
        self.proposal_in = mlp(config.horizon * config.columns, width, width)
        self.trunk = nn.Sequential(nn.LayerNorm(2 * width), mlp(2 * width, width, width), nn.GELU())
        self.return_head = nn.Linear(width, config.atoms)
        self.aux_head = nn.Linear(width, 6 + 3)
        self.register_buffer("support", torch.linspace(config.v_min, config.v_max, config.atoms), persistent=False)

    def forward(self, representation: Tensor, proposal: Tensor) -> CriticOutput:
        """``representation`` (B, D), ``proposal`` (B, H, 16): the critic's output for each pair."""
        clip = self.config.input_clip
        chunk = proposal[..., : self.config.columns].clamp(-clip, clip).flatten(1)
        trunk = self.trunk(torch.cat([self.representation_in(representation), self.proposal_in(chunk)], -1))
        aux = self.aux_head(trunk)
        return CriticOutput(logits=self.return_head(trunk), wrench=aux[:, :6], intensity=torch.sigmoid(aux[:, 6]),
                            progress=torch.sigmoid(aux[:, 7]), success_logit=aux[:, 8])

    def q(self, representation: Tensor, proposal: Tensor) -> Tensor:
        """Q_psi = E[Z_psi]: (B,)."""
        return F.softmax(self(representation, proposal).logits, -1) @ self.support

    def value(self, representation: Tensor, proposals: Tensor) -> Tensor:
        """V_psi(h): (B,), the mean of Q over ``proposals`` (B, K, H, 16), the policy's own for each h."""
        b, k = proposals.shape[:2]
        flat = representation[:, None].expand(-1, k, -1).flatten(0, 1)
        return self.q(flat, proposals.flatten(0, 1)).view(b, k).mean(1)


def project_distribution(next_probs: Tensor, rewards: Tensor, discounts: Tensor, support: Tensor) -> Tensor:
    """The distribution of r + discount * Z' on ``support`` (the C51 projection): (B, atoms).

    Args:
        next_probs: (B, atoms) the successor's distribution on ``support``.
        rewards: (B,) r_t; discounts: (B,) gamma (1 - d_t).
        support: (atoms,) increasing, evenly spaced.
    """
    atoms = support.shape[0]
    v_min, v_max = support[0], support[-1]
    spacing = (v_max - v_min) / (atoms - 1)
    shifted = (rewards[:, None] + discounts[:, None] * support[None]).clamp(v_min, v_max)
    position = (shifted - v_min) / spacing
    lower, upper = position.floor().long(), position.ceil().long()
    lower_weight = torch.where(upper == lower, torch.ones_like(position), upper.to(position.dtype) - position)
    projected = torch.zeros_like(next_probs)
    projected.scatter_add_(1, lower, next_probs * lower_weight)
    projected.scatter_add_(1, upper, next_probs * (1.0 - lower_weight))
    return projected


def distributional_td_loss(critic: ActionWrenchCritic, target: ActionWrenchCritic, representation: Tensor,
                           proposal: Tensor, rewards: Tensor, done: Tensor, next_representation: Tensor,
                           next_proposal: Tensor, gamma: float) -> Tensor:
    """L_Q: the cross-entropy of Z_psi(h, Y) against the projected r + gamma (1 - d) Z_target(h', Y').

    ``proposal`` is the one the rollout's policy made at the decision; ``next_proposal`` the policy's
    proposal at the successor. ``done`` (B,) bool removes the bootstrap at terminal transitions.
    """
    with torch.no_grad():
        next_probs = F.softmax(target(next_representation, next_proposal).logits, -1)
        discounts = gamma * (1.0 - done.to(rewards.dtype))
        goal = project_distribution(next_probs, rewards, discounts, critic.support)
    log_probs = F.log_softmax(critic(representation, proposal).logits, -1)
    return -(goal * log_probs).sum(-1).mean()
