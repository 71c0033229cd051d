"""Sensor models of the cell: the wrist six-axis F/T sensor and the arm's joint encoders."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from facet0_sim.devices.interfaces import WrenchSample


def _check_vector(owner: str, name: str, value: tuple[float, ...], size: int,
                  low: float, high: float, low_inclusive: bool = True) -> None:
    """Raise ValueError naming the field unless value has `size` finite entries in [low, high]."""
    values = np.asarray(value, dtype=float)
    above_low = values >= low if low_inclusive else values > low
    bracket = "[" if low_inclusive else "("
    if values.shape != (size,) or not np.all(np.isfinite(values)) or not np.all(above_low & (values <= high)):
        raise ValueError(f"{owner}.{name} = {value} must be {size} finite values in {bracket}{low}, {high}]")


def _check_scalar(owner: str, name: str, value: float, low: float, high: float) -> None:
    if not (math.isfinite(value) and low <= value <= high):
        raise ValueError(f"{owner}.{name} = {value} out of range [{low}, {high}]")


@dataclass(frozen=True)
class FTSensorConfig:
    """Wrist F/T sensor model, per channel [fx fy fz tx ty tz]; defaults after an ATI Mini45 SI-290-10.

    Args:
        bias: (6,) N, N·m, constant offset added to the true wrench (what a tare removes).
        noise_std: (6,) N, N·m, standard deviation of white Gaussian noise per sample.
        saturation: (6,) N, N·m, measuring range per channel: readings are clipped to ±saturation
            and the sample is flagged saturated.
    """

    bias: tuple[float, ...] = (0.6, -0.4, 1.1, 0.012, -0.008, 0.005)
    noise_std: tuple[float, ...] = (0.06, 0.06, 0.09, 0.0015, 0.0015, 0.001)
    saturation: tuple[float, ...] = (290.0, 290.0, 580.0, 10.0, 10.0, 10.0)

    def __post_init__(self) -> None:
        _check_vector("FTSensorConfig", "bias", self.bias, 6, -1e3, 1e3)
        _check_vector("FTSensorConfig", "noise_std", self.noise_std, 6, 0.0, 1e2)
        _check_vector("FTSensorConfig", "saturation", self.saturation, 6, 0.0, 1e5, low_inclusive=False)

    @classmethod
    def ideal(cls) -> FTSensorConfig:
        """No bias, no noise, a range no contact in the cell reaches."""
        return cls(bias=(0.0,) * 6, noise_std=(0.0,) * 6, saturation=(1e5,) * 6)


class FTSensorModel:
    """Turns the true wrench at ft_site into a raw reading: true + bias + noise, clipped to the range.

    Args:
        config: the sensor's bias, noise and range.
        rng: the generator all noise is drawn from (made from the trial seed by the cell).
    """

    def __init__(self, config: FTSensorConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._bias = np.asarray(config.bias, dtype=float)
        self._noise_std = np.asarray(config.noise_std, dtype=float)
        self._saturation = np.asarray(config.saturation, dtype=float)
        self._rng = rng

    def reset(self, rng: np.random.Generator) -> None:
        """Draw all further noise from rng (a new trial)."""
        self._rng = rng

    def sample(self, true_wrench: np.ndarray, stamp: float) -> WrenchSample:
        """One reading of true_wrench: (6,) [f N; tau N·m] in the sensor frame, at stamp s."""
        reading = true_wrench + self._bias + self._noise_std * self._rng.standard_normal(6)
        saturated = bool(np.any(np.abs(reading) >= self._saturation))
        np.clip(reading, -self._saturation, self._saturation, out=reading)
        return WrenchSample(stamp=stamp, force=reading[:3], torque=reading[3:], saturated=saturated)


@dataclass(frozen=True)
class EncoderConfig:
    """Joint encoder model; the default is near-ideal (a 20-bit absolute encoder, no noise).

    Args:
        resolution: rad per count; positions are quantised to it (0 disables quantisation).
        position_noise_std: rad, white noise added before quantisation.
        velocity_noise_std: rad/s, white noise on the velocity estimate.
    """

    resolution: float = 2.0 * math.pi / 2**20
    position_noise_std: float = 0.0
    velocity_noise_std: float = 0.0

    def __post_init__(self) -> None:
        _check_scalar("EncoderConfig", "resolution", self.resolution, 0.0, 0.01)
        _check_scalar("EncoderConfig", "position_noise_std", self.position_noise_std, 0.0, 0.01)
        _check_scalar("EncoderConfig", "velocity_noise_std", self.velocity_noise_std, 0.0, 1.0)


class JointEncoderModel:
    """Measured joint positions and velocities from the true ones.

    Args:
        config: resolution and noise.
        rng: the generator all noise is drawn from.
    """

    def __init__(self, config: EncoderConfig, rng: np.random.Generator) -> None:
        self.config = config
        self._rng = rng

    def reset(self, rng: np.random.Generator) -> None:
        """Draw all further noise from rng (a new trial)."""
        self._rng = rng

    def positions(self, true_positions: np.ndarray) -> np.ndarray:
        """(n,) rad, noisy and quantised to the resolution."""
        measured = np.array(true_positions, dtype=float)
        if self.config.position_noise_std > 0.0:
            measured += self.config.position_noise_std * self._rng.standard_normal(measured.shape)
        if self.config.resolution > 0.0:
            measured = np.round(measured / self.config.resolution) * self.config.resolution
        return measured

    def velocities(self, true_velocities: np.ndarray) -> np.ndarray:
        """(n,) rad/s with the velocity estimate's noise."""
        measured = np.array(true_velocities, dtype=float)
        if self.config.velocity_noise_std > 0.0:
            measured += self.config.velocity_noise_std * self._rng.standard_normal(measured.shape)
        return measured
