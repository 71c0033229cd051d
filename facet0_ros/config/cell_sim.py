"""cell_sim parameters: the task, seeds, publish rates, the realtime device server and device faults."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from facet0_sim.devices.faults import CAMERA_FAULTS, FT_FAULTS, MAX_WINDOW_S, FaultConfig
from facet0_sim.tasks import TASKS
from msg_schemas.params import check_config, param

MODES = ("realtime", "lockstep")
MAX_SEED = 2**31 - 1


@dataclass(frozen=True)
class CellSimConfig:
    """cell_sim settings."""

    task: str = param("ram", "the task fixture on the chassis", choices=TASKS.names())
    mode: str = param("realtime", "realtime: shared-memory devices, paced to the wall clock; lockstep: stepped "
                                  "per /clock tick", choices=MODES)
    base_seed: int = param(0, "trial k (k = 0, 1, ...) resets with seed base_seed + k unless 'seed' is set",
                           range=(0, MAX_SEED))
    seed: int = param(-1, "seed of the next reset; -1 uses base_seed + the reset count", range=(-1, MAX_SEED),
                      live=True)
    fixture_params_file: str = param("", "YAML of fixture overrides (an unseen module variant); empty for the "
                                         "task's defaults")
    judge_rate_hz: float = param(15.0, "rate of /task/judge (the judge itself runs every control period)",
                                 unit="Hz", range=(1.0, 200.0))
    expert_view_rate_hz: float = param(20.0, "rate of /sim/expert_view (the decision rate)",
                                       unit="Hz", range=(1.0, 200.0))
    frame_rate_hz: float = param(15.0, "realtime: rate at which camera frame sets are rendered into shared memory",
                                 unit="Hz", range=(1.0, 60.0))
    torque_timeout_s: float = param(0.05, "realtime: device time without a fresh torque command before the server "
                                          "commands zero", unit="s", range=(0.005, 1.0))
    max_catch_up_steps: int = param(4, "realtime: control periods one timer pass may step to catch up with the "
                                       "wall clock; a larger backlog is dropped (the realtime factor then falls "
                                       "below 1)", unit="steps", range=(1, 50))
    device_segment: str = param("facet0", "realtime: the shared-memory segment the drivers attach to")
    realtime_priority: int = common.realtime_priority(60)
    fault_ft: str = param("none", "inject an F/T fault in the fault window: stop (no new sample), nan (NaN force "
                                  "and torque), saturate (full scale, flagged saturated); docs/faults.md",
                          choices=FT_FAULTS, live=True)
    fault_camera: str = param("none", "inject a camera fault in the fault window: stall (the last frame set "
                                      "repeats, no new one)", choices=CAMERA_FAULTS, live=True)
    fault_start_s: float = param(0.0, "the fault window opens this long after the trial's reset (sim time)",
                                 unit="s", range=(0.0, MAX_WINDOW_S), live=True)
    fault_duration_s: float = param(MAX_WINDOW_S, "the fault window closes this long after it opened",
                                    unit="s", range=(0.001, MAX_WINDOW_S), live=True)

    def __post_init__(self) -> None:
        check_config(self)

    def faults(self) -> FaultConfig:
        """The device layer's fault config."""
        return FaultConfig(ft=self.fault_ft, camera=self.fault_camera, start_s=self.fault_start_s,
                           duration_s=self.fault_duration_s)
