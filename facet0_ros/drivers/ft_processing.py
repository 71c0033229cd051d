"""F/T processing core: tare, tool-gravity compensation, low-pass filter, validity (no rclpy)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from facet0_sim.devices.interfaces import WrenchSample

RAW_CONVENTIONS = ("support", "load")
FILTER_KINDS = ("first_order", "butterworth", "none")


@dataclass(frozen=True)
class FTConfig:
    """How raw F/T samples become the contact wrench on the tool.

    Args:
        tool_mass: kg, everything distal of the sensor that is not a held part, [0, 20].
        tool_com: (3,) m, the tool's centre of mass in the sensor frame.
        gravity: (3,) m/s², gravity in the base frame.
        raw_convention: "load" if a raw reading is the wrench the tool side applies to the sensor (a
            physical sensor and Cell.wrist_wrench: a free tool at rest reads its weight), "support" if
            it is the wrench the sensor applies to its tool side (MuJoCo's raw force/torque sensor).
        tare_samples: how many valid samples a tare averages, [1, 10000].
        filter_kind: "first_order", "butterworth" (2nd order) or "none".
        cutoff_hz: Hz, the low-pass cutoff, (0, sample_rate_hz / 2).
        sample_rate_hz: Hz, the rate samples arrive at (the filter is designed for it).
        stale_timeout: s, a sample older than this (device clock) is invalid.
    """

    tool_mass: float = 0.0
    tool_com: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81)
    raw_convention: str = "load"
    tare_samples: int = 50
    filter_kind: str = "butterworth"
    cutoff_hz: float = 30.0
    sample_rate_hz: float = 500.0
    stale_timeout: float = 0.02

    def __post_init__(self) -> None:
        if not (np.isfinite(self.tool_mass) and 0.0 <= self.tool_mass <= 20.0):
            raise ValueError(f"FTConfig.tool_mass {self.tool_mass} kg out of range [0, 20]")
        for name in ("tool_com", "gravity"):
            value = getattr(self, name)
            if len(value) != 3 or not np.all(np.isfinite(value)):
                raise ValueError(f"FTConfig.{name} {value!r} must be 3 finite numbers")
        if self.raw_convention not in RAW_CONVENTIONS:
            raise ValueError(f"FTConfig.raw_convention {self.raw_convention!r} not one of {RAW_CONVENTIONS}")
        if not 1 <= self.tare_samples <= 10000:
            raise ValueError(f"FTConfig.tare_samples {self.tare_samples} out of range [1, 10000]")
        if self.filter_kind not in FILTER_KINDS:
            raise ValueError(f"FTConfig.filter_kind {self.filter_kind!r} not one of {FILTER_KINDS}")
        if not 1.0 <= self.sample_rate_hz <= 100000.0:
            raise ValueError(f"FTConfig.sample_rate_hz {self.sample_rate_hz} out of range [1, 100000]")
        if not 0.0 < self.cutoff_hz < self.sample_rate_hz / 2.0:
            raise ValueError(f"FTConfig.cutoff_hz {self.cutoff_hz} out of range (0, {self.sample_rate_hz / 2.0}) "
                             f"(below Nyquist of sample_rate_hz {self.sample_rate_hz})")
        if not 0.0 < self.stale_timeout <= 1.0:
            raise ValueError(f"FTConfig.stale_timeout {self.stale_timeout} s out of range (0, 1]")


@dataclass(frozen=True)
class ProcessedWrench:
    """The contact wrench the environment applies to the tool, in the sensor frame, about its origin.

    Args:
        stamp: device time of the sample, s.
        wrench: (6,) [f N; tau N·m]; all NaN when not valid (never a zero that looks like no contact).
        valid: finite, fresh, in-order input.
        saturated: the sensor flagged a channel at its range (the reading underestimates the load).
        tared: a tare has completed since construction.
    """

    stamp: float
    wrench: np.ndarray
    valid: bool
    saturated: bool
    tared: bool

    @property
    def usable(self) -> bool:
        """Fit to close a force loop on: valid and not saturated."""
        return self.valid and not self.saturated


class LowPassFilter:
    """Per-channel low-pass: first order, or a 2nd-order Butterworth biquad (bilinear transform).

    Args:
        kind: one of FILTER_KINDS.
        cutoff_hz: Hz.
        sample_rate_hz: Hz.
        channels: how many channels are filtered together.
    """

    def __init__(self, kind: str, cutoff_hz: float, sample_rate_hz: float, channels: int = 6) -> None:
        self.kind = kind
        self._b, self._a = self._design(kind, cutoff_hz, sample_rate_hz)
        self._x = np.zeros((2, channels))  # x[n-1], x[n-2]
        self._y = np.zeros((2, channels))  # y[n-1], y[n-2]
        self._primed = False

    @staticmethod
    def _design(kind: str, cutoff_hz: float, sample_rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
        """(b0, b1, b2), (a1, a2) of y[n] = b·x[n..n-2] - a·y[n-1..n-2]; unit gain at DC."""
        if kind == "none":
            return np.array([1.0, 0.0, 0.0]), np.zeros(2)
        if kind == "first_order":
            alpha = 1.0 - np.exp(-2.0 * np.pi * cutoff_hz / sample_rate_hz)  # exact for a sampled RC
            return np.array([alpha, 0.0, 0.0]), np.array([alpha - 1.0, 0.0])
        k = np.tan(np.pi * cutoff_hz / sample_rate_hz)  # pre-warped bilinear transform, Q = 1/sqrt(2)
        norm = 1.0 / (1.0 + np.sqrt(2.0) * k + k * k)
        b0 = k * k * norm
        return np.array([b0, 2.0 * b0, b0]), np.array(
            [2.0 * (k * k - 1.0) * norm, (1.0 - np.sqrt(2.0) * k + k * k) * norm]
        )

    def reset(self) -> None:
        """Forget the history: the next input initialises the filter at rest on that value."""
        self._primed = False

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter one sample x: (channels,); returns the filtered (channels,)."""
        if not self._primed:
            self._x[:] = x
            self._y[:] = x
            self._primed = True
        b, a = self._b, self._a
        y = b[0] * x + b[1] * self._x[0] + b[2] * self._x[1] - a[0] * self._y[0] - a[1] * self._y[1]
        self._x[1] = self._x[0]
        self._x[0] = x
        self._y[1] = self._y[0]
        self._y[0] = y
        return y.copy()


class FTProcessor:
    """Raw WrenchSample + sensor orientation -> the contact wrench on the tool (sensor frame).

    contact = sign * raw - gravity_wrench(R) - bias, then low-pass filtered, where sign is +1 for a
    "load" reading and -1 for a "support" reading, gravity_wrench(R) = [m R^T g; c x m R^T g] is the
    tool's weight in the sensor frame about its origin (quasi-static: the tool's inertial forces are
    not removed), and bias is the mean residual over the samples of the last tare (taken with the
    gravity wrench removed, so a tare in any orientation estimates the sensor offset only). Tare
    after grasping a part to remove the part's weight too. NaN/Inf, stale or out-of-order input gives
    an invalid output whose wrench is NaN; the filter restarts on the next valid sample after a gap.
    A sample more than ``stale_timeout`` older than the last is a restarted device clock, not an
    out-of-order one: the stream restarts there (bias and a tare in progress are kept).

    Args:
        config: the tool and filter parameters.
    """

    def __init__(self, config: FTConfig) -> None:
        self.config = config
        self._sign = -1.0 if config.raw_convention == "support" else 1.0
        self._weight = config.tool_mass * np.asarray(config.gravity, dtype=float)  # (3,) N in base
        self._com = np.asarray(config.tool_com, dtype=float)
        self._filter = LowPassFilter(config.filter_kind, config.cutoff_hz, config.sample_rate_hz)
        self._bias = np.zeros(6)
        self._tare_sum = np.zeros(6)
        self._tare_count = 0
        self._taring = False
        self._tared = False
        self._last_stamp = -np.inf
        self._last_output: ProcessedWrench | None = None

    @property
    def bias(self) -> np.ndarray:
        """(6,) N, N·m, the current sensor bias estimate."""
        return self._bias.copy()

    @property
    def taring(self) -> bool:
        return self._taring

    def reset(self) -> None:
        """Forget the stream (filter state, last stamp, a tare in progress); the bias is kept."""
        self._taring = False
        self._restart_stream()

    def _restart_stream(self) -> None:
        self._filter.reset()
        self._last_stamp = -np.inf
        self._last_output = None

    def request_tare(self) -> None:
        """Average the next ``tare_samples`` valid samples into a new bias (hold the tool free of contact)."""
        self._tare_sum[:] = 0.0
        self._tare_count = 0
        self._taring = True

    def gravity_wrench(self, sensor_rotation: np.ndarray) -> np.ndarray:
        """(6,) the tool's weight [f N; tau N·m] in the sensor frame for sensor_rotation (3, 3) in base."""
        force = sensor_rotation.T @ self._weight
        return np.concatenate([force, np.cross(self._com, force)])

    def process(self, sample: WrenchSample, sensor_rotation: np.ndarray, now: float | None = None) -> ProcessedWrench:
        """Process one raw sample.

        Args:
            sample: the raw reading.
            sensor_rotation: (3, 3) the sensor frame's orientation in the base frame at the sample.
            now: s, the device time the output is used at (default: the sample's stamp).

        Returns:
            the contact wrench on the tool, or an invalid output (NaN wrench).
        """
        now = sample.stamp if now is None else now
        raw = np.concatenate([np.asarray(sample.force, dtype=float).reshape(-1),
                              np.asarray(sample.torque, dtype=float).reshape(-1)])
        rotation = np.asarray(sensor_rotation, dtype=float)
        if raw.shape != (6,) or not (np.all(np.isfinite(raw)) and np.all(np.isfinite(rotation))):
            return self._invalid(sample)
        if not np.isfinite(sample.stamp) or now - sample.stamp > self.config.stale_timeout:
            return self._invalid(sample)
        if sample.stamp < self._last_stamp - self.config.stale_timeout:
            self._restart_stream()  # the device clock restarted (a sim reset, a sensor power cycle)
        elif sample.stamp < self._last_stamp:
            return self._invalid(sample)  # out of order
        if sample.stamp == self._last_stamp and self._last_output is not None:
            return self._last_output  # no new information; the previous output still stands
        if sample.stamp - self._last_stamp > self.config.stale_timeout:
            self._filter.reset()  # after a gap the old filter state describes a stale wrench
        self._last_stamp = sample.stamp
        unbiased = self._sign * raw - self.gravity_wrench(rotation)
        self._accumulate_tare(unbiased)
        wrench = self._filter(unbiased - self._bias)
        self._last_output = ProcessedWrench(sample.stamp, wrench, True, bool(sample.saturated), self._tared)
        return self._last_output

    def _accumulate_tare(self, unbiased: np.ndarray) -> None:
        if not self._taring:
            return
        self._tare_sum += unbiased
        self._tare_count += 1
        if self._tare_count >= self.config.tare_samples:
            self._bias = self._tare_sum / self._tare_count
            self._taring = False
            self._tared = True
            self._filter.reset()  # the bias stepped: restart the filter on the new level

    def _invalid(self, sample: WrenchSample) -> ProcessedWrench:
        stamp = float(sample.stamp) if np.isfinite(sample.stamp) else float("nan")
        return ProcessedWrench(stamp, np.full(6, np.nan), False, bool(sample.saturated), self._tared)
