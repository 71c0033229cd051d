"""task_supervisor parameters: the task, the trial timeout and when to tare."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from facet0_sim.tasks import TASKS
from msg_schemas.params import check_config, param


@dataclass(frozen=True)
class TaskSupervisorConfig:
    """task_supervisor settings."""

    task: str = param("ram", "the task whose sub-goal chain is run (must be the cell's)", choices=TASKS.names())
    trial_timeout_s: float = param(40.0, "a trial not complete after this long (node clock) ends as failed",
                                   unit="s", range=(1.0, 600.0), live=True)
    check_rate_hz: float = param(20.0, "rate of the timeout check", unit="Hz", range=(1.0, 200.0))
    tare_after_pick: bool = param(True, "tare the F/T once a pick completes, so the part's weight is not read as "
                                        "contact", live=True)
    tare_at_start: bool = param(True, "tare the F/T when a trial starts (the tool is free at the home posture)",
                                live=True)
    autostart: bool = common.autostart()

    def __post_init__(self) -> None:
        check_config(self)
