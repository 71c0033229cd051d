"""The building blocks: the shared image encoder, the blocks with a cached prefix, the time embedding, E_w and E_s.

A :class:`Block` attends over its own tokens and, optionally, keys and values handed in from the
prefix block of the same depth (the structured mask of the paper's Fig. 1(b): the prefix never
attends to the action or answer tokens, those read the prefix). The prefix's keys and values are
computed once per decision and reused at every flow step.
"""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from facet0_policy.model.config import EncoderConfig

IMAGE_MEAN = 0.45  # frames are scaled to [0, 1] then centred and scaled by these (the cell's renders)
IMAGE_STD = 0.25


class ImageEncoder(nn.Module):
    """One CNN shared by every view: four convolutions (overall stride 8), pooled to grid² tokens plus one
    spatial-softmax keypoint token, which keeps sub-pixel positions that pooling blurs.

    Args:
        config: channels, grid, width.
    """

    def __init__(self, config: EncoderConfig) -> None:
        super().__init__()
        c1, c2, c3, c4 = config.channels
        self.convs = nn.Sequential(
            nn.Conv2d(3, c1, 5, stride=2, padding=2), nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c2, c3, 3, stride=2, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(c3, c4, 3, stride=1, padding=1), nn.ReLU(inplace=True))
        self.pool = nn.AdaptiveAvgPool2d(config.grid)
        self.to_tokens = nn.Linear(c4, config.width)
        self.keypoints = nn.Conv2d(c4, 32, 1)
        self.to_keypoint_token = nn.Linear(64, config.width)
        self.tokens_per_view = config.grid * config.grid + 1

    def forward(self, images: Tensor) -> Tensor:
        """(N, S, S, 3) uint8 -> (N, grid² + 1, width)."""
        x = (images.permute(0, 3, 1, 2).float() / 255.0 - IMAGE_MEAN) / IMAGE_STD
        features = self.convs(x)
        pooled = self.to_tokens(self.pool(features).flatten(2).transpose(1, 2))
        return torch.cat([pooled, self.to_keypoint_token(spatial_softmax(self.keypoints(features))).unsqueeze(1)], 1)


def spatial_softmax(features: Tensor) -> Tensor:
    """(N, C, h, w) -> (N, 2C) the expected (x, y) in [-1, 1] of each channel's softmax over the map."""
    n, c, h, w = features.shape
    weights = torch.softmax(features.flatten(2), dim=-1).view(n, c, h, w)
    ys = torch.linspace(-1.0, 1.0, h, device=features.device)
    xs = torch.linspace(-1.0, 1.0, w, device=features.device)
    return torch.cat([(weights.sum(2) * xs).sum(-1), (weights.sum(3) * ys).sum(-1)], dim=1)


class Block(nn.Module):
    """Pre-norm transformer block whose attention may also read another stream's keys and values.

    Args:
        width: token width.
        heads: attention heads.
        mlp_ratio: MLP width over ``width``.
    """

    def __init__(self, width: int, heads: int, mlp_ratio: int = 4) -> None:
        super().__init__()
        self.heads = heads
        self.norm1 = nn.LayerNorm(width)
        self.qkv = nn.Linear(width, 3 * width)
        self.out = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width)
        self.mlp = nn.Sequential(nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width))

    def _split(self, x: Tensor) -> Tensor:
        b, n, d = x.shape
        return x.view(b, n, self.heads, d // self.heads).transpose(1, 2)

    def forward(self, x: Tensor, context: tuple[Tensor, Tensor] | None = None, mask: Tensor | None = None
                ) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """(x', (k, v)): this block's output and its own keys and values (for the streams that read it).

        Args:
            x: (B, N, width).
            context: (k, v) of the stream this one reads, (B, heads, M, width / heads), placed before its own.
            mask: (B or 1, 1 or heads, N, M + N) bool, True where attention is allowed.
        """
        q, k, v = (self._split(t) for t in self.qkv(self.norm1(x)).chunk(3, dim=-1))
        keys, values = (torch.cat([context[0], k], 2), torch.cat([context[1], v], 2)) if context else (k, v)
        attended = F.scaled_dot_product_attention(q, keys, values, attn_mask=mask)
        b, _, n, _ = attended.shape
        x = x + self.out(attended.transpose(1, 2).reshape(b, n, -1))
        return x + self.mlp(self.norm2(x)), (k, v)


def time_embedding(tau: Tensor, width: int) -> Tensor:
    """(B,) in [0, 1] -> (B, width) sinusoidal features of the flow time."""
    half = width // 2
    frequencies = torch.exp(-math.log(1000.0) * torch.arange(half, device=tau.device) / half)
    angles = tau[:, None] * 1000.0 * frequencies[None]
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


def mlp(inputs: int, width: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(inputs, width), nn.GELU(), nn.Linear(width, outputs))


class WrenchEncoder(nn.Module):
    """E_w: the K-tick wrench history and its validity mask -> one token."""

    def __init__(self, history_length: int, width: int) -> None:
        super().__init__()
        self.net = mlp(history_length * 7, width, width)

    def forward(self, history: Tensor, mask: Tensor) -> Tensor:
        """(B, K, 6), (B, K) -> (B, 1, width)."""
        valid = mask.float().unsqueeze(-1)
        return self.net(torch.cat([history * valid, valid], -1).flatten(1)).unsqueeze(1)
