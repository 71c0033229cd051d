"""safety_operator parameters: this cell's workspace and keep-out boxes and the per-decision step limits."""
from __future__ import annotations

from dataclasses import dataclass

from facet0_ros.config import common
from facet0_ros.safety.safety_operator import SafetyConfig
from msg_schemas.params import check_config, param

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class SafetyOperatorNodeConfig:
    """safety_operator settings; :meth:`safety` is the core's config.

    The boxes are this cell's S_task: the workspace over the table, and a keep-out over the chassis
    plate wide enough for every randomised chassis pose, 30 mm above its top (a test derives them
    from the sim's chassis geometry and checks these values).
    """

    decision_rate_hz: float = param(20.0, "one safety step per decision: on a new chunk, else at this rate on the "
                                          "held chunk", unit="Hz", range=(1.0, 200.0))
    workspace_min: Vector3 = param((0.25, -0.4, 0.0), "lower corner of the workspace box (base frame)",
                                   unit="m", range=(-2.0, 2.0))
    workspace_max: Vector3 = param((0.75, 0.4, 0.5), "upper corner of the workspace box (base frame; the home "
                                   "posture's TCP, 0.467 m up, lies inside)",
                                   unit="m", range=(-2.0, 2.0))
    keep_out_enabled: bool = param(True, "gate free-space targets around the keep-out box")
    keep_out_min: Vector3 = param((0.37, -0.16, 0.0), "lower corner of the keep-out box over the chassis",
                                  unit="m", range=(-2.0, 2.0))
    keep_out_max: Vector3 = param((0.63, 0.16, 0.042), "upper corner of the keep-out box; its z is the height free "
                                                       "space stays above", unit="m", range=(-2.0, 2.0))
    max_step_translation: float = param(0.01, "the most the safe target translates per decision",
                                        unit="m", range=(1e-4, 0.1))
    max_step_rotation: float = param(0.1, "the most the safe target rotates per decision",
                                     unit="rad", range=(1e-4, 0.5))
    ft_loss_stop_s: float = param(0.2, "no usable /ft/wrench for this long during a contact-critical sub-goal: "
                                        "protective stop (cause ft_fault; the trial ends as ft_fault); /safety/reset "
                                        "is refused until the stream is back", unit="s", range=(0.02, 5.0), live=True)
    state_timeout_s: float = param(0.1, "a measured TCP pose or gripper state older than this: no step (the last "
                                        "target holds)", unit="s", range=(0.005, 2.0), live=True)
    autostart: bool = common.autostart()

    def __post_init__(self) -> None:
        check_config(self)
        self.safety()  # SafetyConfig checks the boxes

    def safety(self) -> SafetyConfig:
        """The SafetyOperator's config."""
        return SafetyConfig(workspace_min=tuple(self.workspace_min), workspace_max=tuple(self.workspace_max),
                            max_step_translation=self.max_step_translation, max_step_rotation=self.max_step_rotation,
                            keep_out_min=tuple(self.keep_out_min) if self.keep_out_enabled else None,
                            keep_out_max=tuple(self.keep_out_max) if self.keep_out_enabled else None)
