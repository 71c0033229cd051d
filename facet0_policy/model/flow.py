"""Conditional flow matching, as the paper writes it: X_tau = (1 - tau) Y + tau eps, U_tau = eps - Y,
tau ~ Beta(1.5, 1), and Euler integration of the learned velocity from tau = 1 (noise) to 0 (data).

Each slice's loss is normalised by its own mask sum (:func:`masked_mse`), so a batch with few
valid rows in one slice does not down-weight that slice's term.
"""
from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor


def sample_tau(batch: int, alpha: float = 1.5, beta: float = 1.0, generator: torch.Generator | None = None,
               device: torch.device | str = "cpu") -> Tensor:
    """(batch,) tau ~ Beta(alpha, beta) (by inverse CDF for beta = 1: tau = u^(1/alpha), else torch's Beta)."""
    if beta == 1.0:
        return torch.rand(batch, generator=generator, device=device) ** (1.0 / alpha)
    return torch.distributions.Beta(alpha, beta).sample((batch,)).to(device)


def interpolate(target: Tensor, noise: Tensor, tau: Tensor) -> tuple[Tensor, Tensor]:
    """(X_tau, U_tau) for a batch: tau (B,) broadcast over the trailing dimensions."""
    t = tau.view(-1, *([1] * (target.dim() - 1)))
    return (1.0 - t) * target + t * noise, noise - target


def masked_mse(prediction: Tensor, target: Tensor, mask: Tensor, weight: Tensor | None = None) -> Tensor:
    """Mean squared error over the rows where ``mask`` holds, normalised by that mask's own sum.

    Args:
        prediction, target: (B, H, C).
        mask: (B, H) bool.
        weight: (B,) a per-sample factor on its rows' errors (value refinement's 1 + lambda c_t), or None; the
            normaliser stays the mask's sum, so the loss is the expectation of the weighted loss.
    """
    per_row = (prediction - target).pow(2).mean(-1)
    valid = mask.to(per_row.dtype)
    weighted = valid if weight is None else valid * weight[:, None].to(per_row.dtype)
    return (per_row * weighted).sum() / valid.sum().clamp(min=1.0)


def euler_integrate(velocity: Callable[[Tensor, Tensor], Tensor], noise: Tensor, steps: int) -> Tensor:
    """Integrate dX/dtau = v(X, tau) from tau = 1 (``noise``) to 0 in ``steps`` equal Euler steps."""
    x = noise
    dt = 1.0 / steps
    for i in range(steps):
        tau = torch.full((x.shape[0],), 1.0 - i * dt, device=x.device, dtype=x.dtype)
        x = x - dt * velocity(x, tau)
    return x
