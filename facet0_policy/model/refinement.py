"""The 20 Hz refinement expert: a direct correction of the coarse chunk near contact.

It reads the coarse chunk (advanced to the decision, relative to the current position and normalised
as the coarse model's output is), the state, the wrench history, the sub-goal and its own encoding
of the wrist view, and returns the chunk plus a learned correction (one forward pass: no flow steps,
to fit the 25 ms decision period). It is trained on the demonstrations' contact-critical samples
with the coarse chunk simulated by corrupting the demonstrated one (a per-chunk offset plus per-row
jitter), so it learns to pull a nearly right chunk onto the demonstrated one.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

from facet0_policy.model.config import ACTION_WIDTH, RELATIVE_WIDTH, STATE_FEATURES, RefinementModelConfig
from facet0_policy.model.flow import masked_mse
from facet0_policy.model.inputs import VERB_IDS
from facet0_policy.model.layers import Block, ImageEncoder, WrenchEncoder, mlp

Batch = dict[str, Tensor]
WRENCH_WEIGHT = 0.1  # as lambda_pre: the refined chunk keeps the joint parameterisation


class RefinementModel(nn.Module):
    """Chunk refinement (see the module docstring).

    Args:
        config: the model's configuration.
    """

    def __init__(self, config: RefinementModelConfig) -> None:
        super().__init__()
        self.config = config
        width = config.width
        self.image_encoder = ImageEncoder(config)
        self.view_embedding = nn.Parameter(torch.zeros(len(config.views), self.image_encoder.tokens_per_view, width))
        self.state_encoder = mlp(STATE_FEATURES, width, width)
        self.wrench_encoder = WrenchEncoder(config.history_length, width)
        self.subgoal_embedding = nn.Embedding(config.max_subgoals, width)
        self.verb_embedding = nn.Embedding(len(VERB_IDS), width)
        self.chunk_in = nn.Linear(RELATIVE_WIDTH, width)
        self.row_position = nn.Parameter(torch.zeros(config.horizon, width))
        self.blocks = nn.ModuleList(Block(width, config.heads, config.expert_width_ratio) for _ in range(config.layers))
        self.norm = nn.LayerNorm(width)
        self.correction_out = nn.Linear(width, RELATIVE_WIDTH)
        nn.init.zeros_(self.correction_out.weight)  # starts as the identity: the coarse chunk passes unchanged
        nn.init.zeros_(self.correction_out.bias)
        for p in (self.view_embedding, self.row_position):
            nn.init.normal_(p, std=0.02)

    def forward(self, batch: Batch, coarse: Tensor) -> Tensor:
        """(B, H, 16) the refined normalised relative chunk from the coarse one (B, H, 16)."""
        images = batch["images"]
        b, v = images.shape[:2]
        visual = self.image_encoder(images.flatten(0, 1)).view(b, v, -1, self.config.width) + self.view_embedding
        condition = torch.stack([self.state_encoder(batch["state"]),
                                 self.wrench_encoder(batch["wrench_history"], batch["wrench_history_mask"])[:, 0],
                                 self.subgoal_embedding(batch["subgoal"]) + self.verb_embedding(batch["verb"])], 1)
        rows = self.chunk_in(coarse) + self.row_position
        tokens = torch.cat([visual.flatten(1, 2), condition, rows], 1)
        for block in self.blocks:
            tokens, _ = block(tokens)
        return coarse + self.correction_out(self.norm(tokens[:, -coarse.shape[1]:]))

    def corrupt(self, target: Tensor, generator: torch.Generator | None = None) -> Tensor:
        """A simulated coarse chunk: the target with a per-chunk offset and per-row jitter, of random scale."""
        b = target.shape[0]
        scale = self.config.coarse_noise * torch.rand(b, 1, 1, generator=generator, device=target.device)
        offset = torch.randn(b, 1, target.shape[2], generator=generator, device=target.device)
        jitter = torch.randn(target.shape, generator=generator, device=target.device) * 0.25
        return target + scale * (offset + jitter)

    def loss(self, batch: Batch, generator: torch.Generator | None = None) -> tuple[Tensor, dict]:
        """Masked MSE of the refined chunk against the demonstrated one (action, and wrench at WRENCH_WEIGHT)."""
        target = batch["target"]
        refined = self(batch, self.corrupt(target, generator))
        l_act = masked_mse(refined[..., :ACTION_WIDTH], target[..., :ACTION_WIDTH], batch["action_mask"])
        l_wr = masked_mse(refined[..., ACTION_WIDTH:], target[..., ACTION_WIDTH:], batch["wrench_mask"])
        return l_act + WRENCH_WEIGHT * l_wr, {"action": float(l_act.detach()), "wrench": float(l_wr.detach())}
