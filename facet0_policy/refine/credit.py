"""Contact-selective credit (the paper's "Contact-Selective Credit" and its appendix).

Three steps, each a pure function of one rollout's arrays:

- :func:`contact_intensity`: c_t in [0, 1] from causally smoothed wrench differences (raw per-step deltas are
  sensor noise); thresholding it gives the contact regime rho_t.
- :func:`credit_scores`: delta_t^(N) = sum_{j<N} r_{t+j} + V(h_{t+N}) - V(h_t), undiscounted, N < H: how far a
  frame outruns the progress rate the critic already expects there.
- :func:`positive_labels`: b_t = 1[delta_t >= q_rho], q_rho the score threshold taken within each regime at one
  positive rate, so the positives are not all free-space progress (a global threshold picks those: decisive
  contact occupies few frames and advances measured progress slowly).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facet0_policy.fields import check_range, load_yaml_config


@dataclass(frozen=True)
class CreditConfig:
    """The contact intensity, the regime, the credit horizon and the positive rate (``params/refine/credit.yaml``).

    Args:
        intensity_window: ticks of the causal average, [1, 100].
        intensity_saturation_n: N per tick of smoothed change at full intensity, (0, 1000].
        contact_threshold: c_t at or above it is the contact regime, [0, 1].
        credit_horizon: N of delta_t^(N), ticks, [1, 49] (below the chunk horizon H = 50).
        positive_rate: the share of positive frames within each regime, (0, 1].
    """

    intensity_window: int = 3
    intensity_saturation_n: float = 5.0
    contact_threshold: float = 0.2
    credit_horizon: int = 10
    positive_rate: float = 0.2

    def __post_init__(self) -> None:
        for name, low, high in (("intensity_window", 1, 100), ("intensity_saturation_n", 1e-6, 1000.0),
                                ("contact_threshold", 0.0, 1.0), ("credit_horizon", 1, 49),
                                ("positive_rate", 1e-6, 1.0)):
            check_range("CreditConfig", name, getattr(self, name), low, high,
                        integral=name in ("intensity_window", "credit_horizon"))

    @classmethod
    def load(cls, path: Path) -> CreditConfig:
        """The config in the YAML file ``path`` (``params/refine/credit.yaml``)."""
        return load_yaml_config(cls, path)


def contact_intensity(wrench: np.ndarray, window: int, saturation: float) -> np.ndarray:
    """c_t: (T,) in [0, 1], the causal moving average over ``window`` steps of |w_t - w_{t-1}|, over ``saturation``.

    Args:
        wrench: (T, 6) N, N·m, the measured wrist wrench on the rollout's timeline.
        window: steps of the causal average (>= 1): the shortest that lifts a contact onset above sensor noise.
        saturation: the smoothed difference (N per step) that counts as full intensity (> 0).
    """
    if window < 1:
        raise ValueError(f"contact_intensity: window = {window}, allowed >= 1")
    if not saturation > 0:
        raise ValueError(f"contact_intensity: saturation = {saturation}, allowed > 0")
    wrench = np.asarray(wrench, float)
    if wrench.ndim != 2 or wrench.shape[1] != 6:
        raise ValueError(f"contact_intensity: wrench of shape {wrench.shape}, expected (T, 6)")
    change = np.linalg.norm(np.diff(wrench, axis=0, prepend=wrench[:1]), axis=1)
    total = np.cumsum(change)
    lagged = np.concatenate([np.zeros(window), total[:-window]]) if len(total) > window else np.zeros_like(total)
    count = np.minimum(np.arange(1, len(change) + 1), window)
    return np.clip((total - lagged) / count / saturation, 0.0, 1.0)


def credit_scores(rewards: np.ndarray, values: np.ndarray, horizon: int, terminal: bool) -> np.ndarray:
    """delta_t^(N): (T,) for rewards r_t and values V(h_t) of one rollout.

    Args:
        rewards: (T,) the step rewards.
        values: (T,) V(h_t), the critic's value of the policy's own proposals.
        horizon: N, the credit horizon (>= 1; below the chunk horizon H).
        terminal: the rollout ended in a terminal state (past its end V is 0; otherwise the last V stands).
    """
    rewards, values = np.asarray(rewards, float), np.asarray(values, float)
    if rewards.shape != values.shape or rewards.ndim != 1:
        raise ValueError(f"credit_scores: rewards {rewards.shape} and values {values.shape} must be the same (T,)")
    if horizon < 1:
        raise ValueError(f"credit_scores: horizon = {horizon}, allowed >= 1")
    count = len(rewards)
    cumulative = np.concatenate([[0.0], np.cumsum(rewards)])
    ahead = np.arange(count) + horizon
    reward_sum = cumulative[np.minimum(ahead, count)] - cumulative[:count]
    bootstrap = np.where(ahead < count, values[np.minimum(ahead, count - 1)], 0.0 if terminal else values[-1])
    return reward_sum + bootstrap - values


def positive_labels(scores: np.ndarray, in_contact: np.ndarray, rate: float) -> np.ndarray:
    """b_t: (T,) bool, the top ``rate`` of the scores within each regime (contact, free) separately.

    Each regime gets the same positive rate, so the overall rate matches ``rate`` whatever the regimes' sizes.

    Args:
        scores: (T,) delta_t^(N), over one or many rollouts.
        in_contact: (T,) bool, the regime rho_t ("contact" where True).
        rate: the positive fraction, (0, 1].
    """
    scores, in_contact = np.asarray(scores, float), np.asarray(in_contact, bool)
    if scores.shape != in_contact.shape:
        raise ValueError(f"positive_labels: scores {scores.shape} and in_contact {in_contact.shape} differ")
    if not 0.0 < rate <= 1.0:
        raise ValueError(f"positive_labels: rate = {rate}, allowed (0, 1]")
    labels = np.zeros(scores.shape, bool)
    for regime in (True, False):
        members = np.flatnonzero(in_contact == regime)
        if len(members):
            ranked = members[np.argsort(-scores[members], kind="stable")]
            labels[ranked[:max(1, round(rate * len(members)))]] = True
    return labels
