"""The parameters both policy nodes share: which backend, its checkpoint and device, and input ages."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_policy.interface import DEVICES, BackendConfig, check_layout
from facet0_ros.config import common
from facet0_sim.tasks import TASKS
from msg_schemas.contract import load_contract
from msg_schemas.params import check_config, param


@dataclass(frozen=True)
class PolicyNodeConfig:
    """Settings both policy nodes share; :meth:`backend_config` is what the backend is built from."""

    rate_hz: float = param(10.0, "decision rate", unit="Hz", range=(5.0, 10.0))
    backend: str = param("scripted", "policy backend by registry name (entry-point group facet0.policy_backends)")
    checkpoint: str = param("", "path of the backend's checkpoint; empty for a backend without weights "
                                "(a non-empty path must exist)")
    device: str = param("cpu", "where a learned backend runs inference", choices=DEVICES)
    task: str = param("ram", "the task the policy runs", choices=TASKS.names())
    state_max_age_s: float = param(0.05, "a TCP pose or gripper state older than this is stale: the node holds",
                                   unit="s", range=(0.005, 1.0))
    expert_view_max_age_s: float = param(0.15, "a privileged /sim/expert_view older than this (since arrival) is "
                                               "not used", unit="s", range=(0.01, 2.0))
    wrench_history_length: int = param(10, "K, ticks of /ft/wrench history on the 15 Hz data timeline",
                                       range=(1, 100))
    wrench_max_gap_s: float = param(0.02, "a history tick whose latest wrench sample is older than this is masked",
                                    unit="s", range=(0.001, 0.5))
    horizon: int = param(50, "H, rows per chunk; must equal the contract's chunk_layout.horizon", range=(1, 1000))
    contact_force_n: float = param(1.0, "scripted backend: a measured force at or above this is contact (the "
                                        "predicted wrench is then the reaction to the sub-goal's setpoint)",
                                   unit="N", range=(0.01, 100.0))
    autostart: bool = common.autostart()

    def __post_init__(self) -> None:
        check_config(self)
        layout = load_contract().chunk_layout
        check_layout(layout.columns, layout.executable_columns, layout.horizon, layout.row_period_s)
        if self.horizon != layout.horizon:
            raise ValueError(f"{type(self).__name__}.horizon = {self.horizon}, the contract's chunk_layout "
                             f"fixes it to {layout.horizon}")
        try:
            self.backend_config()
        except ValueError as error:  # e.g. a checkpoint that does not exist, named by its parameter
            raise ValueError(f"{type(self).__name__}: {error}") from None

    def backend_config(self) -> BackendConfig:
        """What the backend is built from: these parameters and the contract's row period."""
        return BackendConfig(task=self.task, horizon=self.horizon,
                             row_period_s=load_contract().chunk_layout.row_period_s,
                             contact_force_n=self.contact_force_n, checkpoint=self.checkpoint, device=self.device)
