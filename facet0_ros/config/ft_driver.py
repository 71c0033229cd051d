"""ft_driver parameters: the wrist F/T processing (tool gravity, tare, filter, staleness) for this cell's tool."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from facet0_ros.drivers.ft_processing import FILTER_KINDS, RAW_CONVENTIONS, FTConfig
from msg_schemas.params import check_config, param


@dataclass(frozen=True)
class FTDriverConfig:
    """ft_driver settings; the processing fields become an :class:`FTConfig`.

    The tool values are this cell's hand (``Cell.tool_mass()``, ``Cell.tool_com()``; a test checks
    them against the sim). Tare and staleness are set for one sample per 5 ms control period, the
    rate the device delivers in every mode.
    """

    sample_rate_hz: float = param(200.0, "the device sample rate (the loop rate when sample_trigger is timer); "
                                         "the low-pass filter is designed for it", unit="Hz", range=(200.0, 1000.0))
    tool_mass: float = param(0.86, "mass distal of the sensor (hand, fingers), removed as m R^T g",
                             unit="kg", range=(0.0, 20.0))
    tool_com: tuple[float, float, float] = param((-0.00849, 0.0, 0.04726), "tool centre of mass in the sensor frame",
                                                 unit="m", range=(-0.5, 0.5))
    gravity: tuple[float, float, float] = param((0.0, 0.0, -9.81), "gravity in the base frame",
                                                unit="m/s²", range=(-20.0, 20.0))
    raw_convention: str = param("load", "sign of the raw reading: 'load' (tool on sensor: a free tool reads its "
                                        "weight, as this cell's sensor does) or 'support' (sensor on tool)",
                                choices=RAW_CONVENTIONS)
    tare_samples: int = param(20, "valid samples a tare averages into the bias (0.1 s at 200 Hz)",
                              unit="samples", range=(1, 10000))
    filter_kind: str = param("butterworth", "low-pass filter", choices=FILTER_KINDS)
    cutoff_hz: float = param(30.0, "low-pass cutoff, below sample_rate_hz / 2", unit="Hz", range=(0.1, 499.0))
    stale_timeout_s: float = param(0.0125, "a raw sample older than this (device clock) is invalid: 2.5 periods "
                                           "at 200 Hz", unit="s", range=(0.001, 1.0))
    stream_timeout_s: float = param(0.05, "no new usable sample (fresh, finite, not saturated) for this long once the "
                                          "stream has started: /diagnostics ERROR", unit="s", range=(0.005, 5.0),
                                    live=True)
    joint_state_timeout_s: float = param(0.05, "sensor orientation from /joint_states older than this is not used",
                                         unit="s", range=(0.002, 1.0), live=True)
    tare_on_activate: bool = param(True, "start a tare on activation (hold the tool free of contact)")
    stamp_source: str = common.stamp_source()
    sample_trigger: str = common.sample_trigger()
    autostart: bool = common.autostart()
    device_backend: str = common.device_backend()
    device_segment: str = common.device_segment()
    device_attach_timeout_s: float = common.device_attach_timeout()
    realtime_priority: int = common.realtime_priority(70)

    def __post_init__(self) -> None:
        check_config(self)
        self.processing()  # FTConfig checks the cross-field limits (cutoff below Nyquist)

    def processing(self) -> FTConfig:
        """The FTProcessor's config."""
        return FTConfig(
            tool_mass=self.tool_mass, tool_com=tuple(self.tool_com), gravity=tuple(self.gravity),
            raw_convention=self.raw_convention, tare_samples=self.tare_samples,
            filter_kind=self.filter_kind, cutoff_hz=self.cutoff_hz, sample_rate_hz=self.sample_rate_hz,
            stale_timeout=self.stale_timeout_s,
        )
