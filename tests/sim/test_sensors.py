"""Sensor models: F/T bias, noise, saturation and determinism; joint encoder resolution and noise."""
from __future__ import annotations

import numpy as np
import pytest

from facet0_sim.sensors import (
    EncoderConfig,
    FTSensorConfig,
    FTSensorModel,
    JointEncoderModel,
)

N_SAMPLES = 20000
BIAS = (1.0, -2.0, 0.5, 0.01, -0.02, 0.03)
NOISE = (0.1, 0.2, 0.3, 0.001, 0.002, 0.003)


def _readings(model: FTSensorModel, wrench: np.ndarray, n: int) -> np.ndarray:
    samples = [model.sample(wrench, stamp=0.001 * k) for k in range(n)]
    return np.array([np.r_[s.force, s.torque] for s in samples])


def test_ft_bias_and_noise_statistics() -> None:
    model = FTSensorModel(FTSensorConfig(bias=BIAS, noise_std=NOISE), np.random.default_rng(0))
    true = np.array([3.0, 0.0, -5.0, 0.1, 0.0, 0.0])
    readings = _readings(model, true, N_SAMPLES)
    standard_error = np.array(NOISE) / np.sqrt(N_SAMPLES)
    assert np.all(np.abs(readings.mean(axis=0) - (true + BIAS)) < 4.0 * standard_error)
    np.testing.assert_allclose(readings.std(axis=0), NOISE, rtol=0.03)
    # Channels are independent.
    correlation = np.corrcoef(readings.T)
    assert np.abs(correlation - np.eye(6)).max() < 0.05


def test_ideal_sensor_reads_the_true_wrench() -> None:
    model = FTSensorModel(FTSensorConfig.ideal(), np.random.default_rng(0))
    true = np.array([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    sample = model.sample(true, stamp=0.5)
    np.testing.assert_array_equal(np.r_[sample.force, sample.torque], true)
    assert sample.stamp == 0.5 and not sample.saturated


def test_saturation_clips_and_flags() -> None:
    config = FTSensorConfig(bias=(0.0,) * 6, noise_std=(0.0,) * 6, saturation=(100, 100, 200, 5, 5, 5))
    model = FTSensorModel(config, np.random.default_rng(0))
    within = model.sample(np.array([99.0, -99.0, 199.0, 4.9, -4.9, 0.0]), stamp=0.0)
    beyond = model.sample(np.array([10.0, 0.0, -350.0, 0.0, 0.0, 6.0]), stamp=0.0)
    assert not within.saturated
    assert beyond.saturated
    np.testing.assert_array_equal(beyond.force, [10.0, 0.0, -200.0])
    np.testing.assert_array_equal(beyond.torque, [0.0, 0.0, 5.0])


def test_ft_noise_is_deterministic_per_seed() -> None:
    wrench = np.zeros(6)
    first = _readings(FTSensorModel(FTSensorConfig(), np.random.default_rng(5)), wrench, 50)
    again = _readings(FTSensorModel(FTSensorConfig(), np.random.default_rng(5)), wrench, 50)
    other = _readings(FTSensorModel(FTSensorConfig(), np.random.default_rng(6)), wrench, 50)
    np.testing.assert_array_equal(first, again)
    assert np.abs(first - other).max() > 0.0
    model = FTSensorModel(FTSensorConfig(), np.random.default_rng(99))
    model.reset(np.random.default_rng(5))
    np.testing.assert_array_equal(_readings(model, wrench, 50), first)


@pytest.mark.parametrize("kwargs, field", [
    ({"noise_std": (-0.1,) + (0.0,) * 5}, "noise_std"),
    ({"bias": (0.0,) * 5}, "bias"),
    ({"saturation": (0.0,) * 6}, "saturation"),
    ({"bias": (np.nan,) * 6}, "bias"),
])
def test_ft_config_errors_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=f"FTSensorConfig.{field}"):
        FTSensorConfig(**kwargs)


def test_encoder_quantises_to_its_resolution() -> None:
    resolution = 1e-3
    encoder = JointEncoderModel(EncoderConfig(resolution=resolution), np.random.default_rng(0))
    true = np.random.default_rng(1).uniform(-2.0, 2.0, 1000)
    measured = encoder.positions(true)
    assert np.abs(measured - true).max() <= resolution / 2 + 1e-12
    np.testing.assert_allclose(measured / resolution, np.round(measured / resolution), atol=1e-9)
    coarse = JointEncoderModel(EncoderConfig(resolution=1e-2), np.random.default_rng(0)).positions(true)
    assert np.abs(coarse - true).mean() > 5.0 * np.abs(measured - true).mean()  # coarser: larger error


def test_default_encoder_is_near_ideal_and_noise_is_seeded() -> None:
    true = np.linspace(-1.0, 1.0, 7)
    ideal = JointEncoderModel(EncoderConfig(), np.random.default_rng(0))
    assert np.abs(ideal.positions(true) - true).max() < 1e-5
    np.testing.assert_array_equal(ideal.velocities(true), true)
    noisy_config = EncoderConfig(resolution=0.0, position_noise_std=1e-3, velocity_noise_std=0.01)
    first = JointEncoderModel(noisy_config, np.random.default_rng(3))
    again = JointEncoderModel(noisy_config, np.random.default_rng(3))
    samples = np.array([first.velocities(np.zeros(7)) for _ in range(4000)])
    np.testing.assert_allclose(samples.std(), 0.01, rtol=0.05)
    np.testing.assert_array_equal(
        JointEncoderModel(noisy_config, np.random.default_rng(3)).positions(true),
        again.positions(true))


def test_encoder_config_errors_name_the_field() -> None:
    with pytest.raises(ValueError, match="EncoderConfig.resolution"):
        EncoderConfig(resolution=-1.0)
    with pytest.raises(ValueError, match="EncoderConfig.velocity_noise_std"):
        EncoderConfig(velocity_noise_std=float("inf"))
