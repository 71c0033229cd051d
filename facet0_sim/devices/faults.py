"""Device-layer fault injection: a window of device time and the faulty F/T samples and frame sets it makes.

Pure numpy (layer 1). One :class:`FaultInjector` sits between a cell's sensors and whoever reads
them: the in-process devices and the shared-memory server (which reads through them) both pass
every F/T sample and frame set through it, so lockstep and realtime see the same faults. The window
is in device time, which is sim time since the trial's reset for the MuJoCo cell.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from facet0_sim.devices.interfaces import FrameSet, WrenchSample

FT_FAULTS = ("none", "stop", "nan", "saturate")
CAMERA_FAULTS = ("none", "stall")
MAX_WINDOW_S = 600.0  # the longest trial (task_supervisor trial_timeout_s)


@dataclass(frozen=True)
class FaultConfig:
    """Which faults to inject, and when.

    Args:
        ft: "none"; "stop": the stream stops, every read returns the last sample delivered before
            the window (same stamp: no new sample); "nan": samples keep coming with NaN force and
            torque; "saturate": every channel at full scale (±``ft_range``) toward its true sign,
            flagged saturated.
        camera: "none"; "stall": every read returns the last frame set delivered before the window.
        start_s: s of device time (since the trial's reset) at which the window opens, [0, 600].
        duration_s: s the window stays open, (0, 600]; the faults end at start_s + duration_s.
    """

    ft: str = "none"
    camera: str = "none"
    start_s: float = 0.0
    duration_s: float = MAX_WINDOW_S

    def __post_init__(self) -> None:
        if self.ft not in FT_FAULTS:
            raise ValueError(f"FaultConfig.ft = {self.ft!r}, allowed {FT_FAULTS}")
        if self.camera not in CAMERA_FAULTS:
            raise ValueError(f"FaultConfig.camera = {self.camera!r}, allowed {CAMERA_FAULTS}")
        if not (math.isfinite(self.start_s) and 0.0 <= self.start_s <= MAX_WINDOW_S):
            raise ValueError(f"FaultConfig.start_s = {self.start_s} s, allowed [0, {MAX_WINDOW_S:g}]")
        if not (math.isfinite(self.duration_s) and 0.0 < self.duration_s <= MAX_WINDOW_S):
            raise ValueError(f"FaultConfig.duration_s = {self.duration_s} s, allowed (0, {MAX_WINDOW_S:g}]")

    @property
    def any(self) -> bool:
        """Some fault is configured (whether or not its window is open)."""
        return self.ft != "none" or self.camera != "none"

    def open_at(self, time_s: float) -> bool:
        """The window is open at device time ``time_s``: start_s <= t < start_s + duration_s (to 1 ns, so
        that a clock summed from control periods opens and closes it at the period it names)."""
        return self.start_s - 1e-9 <= time_s < self.start_s + self.duration_s - 1e-9


@dataclass(frozen=True)
class FaultCounts:
    """What an injector has done since construction.

    Args:
        ft_samples: F/T reads answered with a faulty sample (held, NaN or saturated).
        frame_reads: camera reads answered with a held frame set.
    """

    ft_samples: int
    frame_reads: int


class FaultInjector:
    """Applies a :class:`FaultConfig` to the samples of one cell's F/T sensor and cameras.

    Holding needs the last sample delivered before the window: the injector remembers it. A stamp
    earlier than the last one seen is a device-clock restart (a trial reset): what was held is
    forgotten, so a stop that opens at 0 s delivers the reset's first sample and then nothing new.

    Args:
        ft_range: (6,) N, N·m, the sensor's measuring range, the level a saturated channel reads.
        config: the faults and their window; ``config`` may be replaced at any time (a live change).
    """

    def __init__(self, ft_range: tuple[float, ...], config: FaultConfig = FaultConfig()) -> None:
        range_ = np.asarray(ft_range, dtype=np.float64)
        if range_.shape != (6,) or not np.all(np.isfinite(range_) & (range_ > 0.0)):
            raise ValueError(f"FaultInjector.ft_range = {ft_range!r}, expected 6 positive finite N, N·m")
        self.config = config
        self._range = range_
        self._ft: WrenchSample | None = None  # the last F/T sample delivered
        self._frames: FrameSet | None = None  # the last frame set delivered
        self._ft_faulty = 0
        self._frames_held = 0

    def counts(self) -> FaultCounts:
        return FaultCounts(self._ft_faulty, self._frames_held)

    def ft(self, sample: WrenchSample) -> WrenchSample:
        """The sample a reader gets for the true ``sample`` (taken at ``sample.stamp``, device time)."""
        if self._ft is not None and sample.stamp < self._ft.stamp:
            self._ft = None  # the device clock restarted
        kind = self.config.ft
        if kind == "none" or not self.config.open_at(sample.stamp):
            self._ft = sample
            return sample
        self._ft_faulty += 1
        if kind == "stop":
            if self._ft is None:
                self._ft = sample
            return self._ft
        if kind == "nan":
            faulty = replace(sample, force=np.full(3, np.nan), torque=np.full(3, np.nan))
        else:  # saturate
            raw = np.concatenate([np.asarray(sample.force, dtype=np.float64).reshape(3),
                                  np.asarray(sample.torque, dtype=np.float64).reshape(3)])
            pinned = np.where(raw < 0.0, -self._range, self._range)
            faulty = replace(sample, force=pinned[:3], torque=pinned[3:], saturated=True)
        self._ft = faulty
        return faulty

    def frames(self, frames: FrameSet) -> FrameSet:
        """The frame set a reader gets for the true ``frames`` (rendered at ``frames.stamp``, device time)."""
        if self._frames is not None and frames.stamp < self._frames.stamp:
            self._frames = None
        if self.config.camera == "none" or not self.config.open_at(frames.stamp):
            self._frames = frames
            return frames
        self._frames_held += 1
        if self._frames is None:
            self._frames = frames
        return self._frames

    def held_frames(self, time_s: float) -> FrameSet | None:
        """The held frame set if a camera read at device time ``time_s`` falls in a stall (counted), else
        None; lets a device skip rendering a frame set nobody will see."""
        held = self._frames
        if self.config.camera != "stall" or held is None or not self.config.open_at(time_s) or time_s < held.stamp:
            return None
        self._frames_held += 1
        return held
