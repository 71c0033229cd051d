"""Flow matching as the coarse policy trains it: a toy distribution is learned, and each slice's loss is
normalised by its own mask."""
from __future__ import annotations

import torch
from torch import nn

from facet0_policy.model.flow import euler_integrate, interpolate, masked_mse, sample_tau


def test_sampling_recovers_a_two_mode_toy_distribution() -> None:
    torch.manual_seed(0)
    generator = torch.Generator().manual_seed(0)
    centres = torch.tensor([[-2.0, 1.0], [2.0, -1.0]])

    def data(n: int) -> torch.Tensor:
        return centres[torch.randint(0, 2, (n,), generator=generator)] + 0.1 * torch.randn(n, 2, generator=generator)

    net = nn.Sequential(nn.Linear(3, 128), nn.SiLU(), nn.Linear(128, 128), nn.SiLU(), nn.Linear(128, 2))
    optimizer = torch.optim.Adam(net.parameters(), 3e-3)
    for _ in range(1500):
        y = data(256)
        tau = sample_tau(256, generator=generator)
        x, u = interpolate(y, torch.randn(y.shape, generator=generator), tau)
        loss = (net(torch.cat([x, tau[:, None]], 1)) - u).pow(2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    with torch.no_grad():
        samples = euler_integrate(lambda x, tau: net(torch.cat([x, tau[:, None]], 1)),
                                  torch.randn(2000, 2, generator=generator), steps=20)
    nearest = torch.cdist(samples, centres).argmin(1)
    distance = torch.cdist(samples, centres).min(1).values
    share = nearest.float().mean()
    assert 0.4 < share < 0.6, share  # both modes, in proportion
    assert distance.median() < 0.25, distance.median()  # on the modes, not between them
    assert torch.allclose(samples[nearest == 1].mean(0), centres[1], atol=0.15)


def test_tau_follows_beta_one_and_a_half_one() -> None:
    tau = sample_tau(200_000, 1.5, 1.0, torch.Generator().manual_seed(1))
    assert 0.0 <= tau.min() and tau.max() <= 1.0
    assert abs(tau.mean().item() - 0.6) < 0.005  # E[Beta(1.5, 1)] = 1.5 / 2.5
    assert abs((tau < 0.5).float().mean().item() - 0.5 ** 1.5) < 0.005  # its CDF is tau^1.5


def test_interpolation_endpoints_and_velocity() -> None:
    y, eps = torch.randn(4, 50, 16), torch.randn(4, 50, 16)
    x0, u = interpolate(y, eps, torch.zeros(4))
    x1, _ = interpolate(y, eps, torch.ones(4))
    assert torch.equal(x0, y) and torch.equal(x1, eps) and torch.equal(u, eps - y)


def test_a_slice_with_few_valid_rows_keeps_its_weight() -> None:
    prediction, target = torch.zeros(8, 50, 6), torch.ones(8, 50, 6)  # every row is off by 1 in every column
    everything = torch.ones(8, 50, dtype=torch.bool)
    one_row = torch.zeros(8, 50, dtype=torch.bool)
    one_row[3, 17] = True
    assert masked_mse(prediction, target, everything) == masked_mse(prediction, target, one_row) == 1.0
    shared_denominator = (prediction - target).pow(2).mean(-1)[one_row].sum() / everything.sum()
    assert shared_denominator < 0.01  # what a shared denominator would have made of the same error


def test_masked_rows_do_not_count() -> None:
    prediction, target = torch.zeros(2, 5, 3), torch.zeros(2, 5, 3)
    target[:, 4] = 100.0  # padding rows with garbage
    mask = torch.ones(2, 5, dtype=torch.bool)
    mask[:, 4] = False
    assert masked_mse(prediction, target, mask) == 0.0
    assert masked_mse(prediction, target, torch.zeros(2, 5, dtype=torch.bool)) == 0.0  # no valid row: no NaN
