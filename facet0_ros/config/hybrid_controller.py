"""hybrid_controller parameters: the gains of the hybrid force–position law, input timeouts, the interpolator."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from facet0_ros.config import common
from facet0_ros.control.hybrid_controller import HybridControllerConfig
from facet0_ros.control.interpolation import InterpolatorConfig
from msg_schemas.params import check_config, param

_C = HybridControllerConfig()
_I = InterpolatorConfig()
Vector6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True)
class HybridControllerNodeConfig:
    """hybrid_controller settings; :meth:`controller` and :meth:`interpolation` are the cores' configs.

    The gain values are the law's own defaults (:class:`HybridControllerConfig`), tuned on the cell.
    """

    rate_hz: float = param(200.0, "control rate; the controller's period and the interpolator's step are 1 / rate_hz",
                           unit="Hz", range=(50.0, 1000.0))
    stiffness: Vector6 = param(_C.stiffness, "impedance K on position axes: W = K e + D (v_d - v), task frame "
                                             "[x y z rx ry rz]", unit="N/m, N·m/rad", range=(0.0, 20000.0))
    damping_ratio: float = param(_C.damping_ratio, "zeta: D_i = 2 zeta sqrt(K_i Lambda_ii)",
                                 range=(0.0, 5.0), live=True)
    force_kp: float = param(_C.force_kp, "force axes: W = F_d + kp (F_d - F) + ki ∫(F_d - F) dt - D_f v",
                            range=(0.0, 10.0), live=True)
    force_ki: float = param(_C.force_ki, "integral gain of the force law", unit="1/s", range=(0.0, 200.0), live=True)
    force_integral_limit: Vector6 = param(_C.force_integral_limit, "anti-windup clamp on |ki ∫(F_d - F) dt| per axis",
                                          unit="N, N·m", range=(0.0, 500.0))
    force_damping: Vector6 = param(_C.force_damping, "D_f on force axes", unit="N·s/m, N·m·s/rad",
                                   range=(0.0, 5000.0))
    contact_threshold: Vector6 = param(_C.contact_threshold, "a force axis is in contact once the applied wrench "
                                                             "along F_d reaches min(this, |F_d|/2)",
                                       unit="N, N·m", range=(0.0, 100.0))
    approach_speed: float = param(_C.approach_speed, "a force axis not yet in contact drives at most "
                                                     "D_f (approach_speed - v)", unit="m/s", range=(1e-4, 0.5),
                                  live=True)
    max_position_error: float = param(_C.max_position_error, "clip on the position error fed to the impedance",
                                      unit="m", range=(1e-4, 0.5))
    max_orientation_error: float = param(_C.max_orientation_error, "clip on the orientation error fed to the "
                                                                   "impedance", unit="rad", range=(1e-3, 3.14))
    max_wrench: Vector6 = param(_C.max_wrench, "per-axis clip on the commanded task-frame wrench",
                                unit="N, N·m", range=(1e-3, 1000.0))
    max_torque_step: float = param(_C.max_torque_step, "the most a joint torque changes per period",
                                   unit="N·m", range=(1e-3, 100.0))
    nullspace_stiffness: float = param(_C.nullspace_stiffness, "tau_0 = k_ns (q_nominal - q) - d_ns dq, projected "
                                                               "into the null space", unit="N·m/rad",
                                       range=(0.0, 500.0), live=True)
    nullspace_damping: float = param(_C.nullspace_damping, "d_ns of the null-space law", unit="N·m·s/rad",
                                     range=(0.0, 100.0), live=True)
    engage_distance: float = param(_C.engage_distance, "a force axis engages when its target is this far ahead of "
                                                       "the tool, retracts when behind", unit="m", range=(0.0, 0.1),
                                   live=True)
    reapproach_time: float = param(_C.reapproach_time, "for this long after a missing wrench is back, a force axis "
                                                       "not in contact approaches along F_d at most approach_speed "
                                                       "until it engages; then the limit rises at 0.5 m/s²",
                                   unit="s", range=(0.0, 10.0), live=True)
    blend_time: float = param(_C.blend_time, "the wrench blends from the old to the new mode over this time at a "
                                             "switch", unit="s", range=(0.0, 5.0), live=True)
    wrench_timeout_s: float = param(_C.wrench_timeout, "a wrench older than this is missing: force axes hold "
                                                       "position", unit="s", range=(0.002, 1.0))
    target_timeout_s: float = param(0.5, "no safety target for this long: flagged stale; the last safe target holds",
                                    unit="s", range=(0.01, 10.0), live=True)
    joint_state_timeout_s: float = param(0.02, "joint states older than this: no command (the arm driver times out "
                                               "to zero torque)", unit="s", range=(0.002, 1.0), live=True)
    smoothing_enabled: bool = param(_I.enabled, "jerk-limited interpolation between targets")
    max_linear_velocity: float = param(_I.max_linear_velocity, "interpolator limit per base axis",
                                       unit="m/s", range=(1e-3, 2.0))
    max_linear_acceleration: float = param(_I.max_linear_acceleration, "interpolator limit",
                                           unit="m/s²", range=(1e-3, 50.0))
    max_linear_jerk: float = param(_I.max_linear_jerk, "interpolator limit", unit="m/s³", range=(1e-3, 5000.0))
    max_angular_velocity: float = param(_I.max_angular_velocity, "interpolator limit per rotation-vector component",
                                        unit="rad/s", range=(1e-3, 10.0))
    max_angular_acceleration: float = param(_I.max_angular_acceleration, "interpolator limit",
                                            unit="rad/s²", range=(1e-3, 200.0))
    max_angular_jerk: float = param(_I.max_angular_jerk, "interpolator limit", unit="rad/s³", range=(1e-3, 50000.0))
    autostart: bool = common.autostart()
    realtime_priority: int = common.realtime_priority(70)

    def __post_init__(self) -> None:
        check_config(self)
        self.controller()  # HybridControllerConfig / InterpolatorConfig check the cross-field limits
        self.interpolation()

    def _shared(self, core_type: type) -> dict:
        """This config's values for the fields of ``core_type`` that share a parameter's name."""
        names = {f.name for f in dataclasses.fields(self)}
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(core_type) if f.name in names}

    def controller(self) -> HybridControllerConfig:
        return HybridControllerConfig(period=1.0 / self.rate_hz, wrench_timeout=self.wrench_timeout_s,
                                      **self._shared(HybridControllerConfig))

    def interpolation(self) -> InterpolatorConfig:
        return InterpolatorConfig(enabled=self.smoothing_enabled, period=1.0 / self.rate_hz,
                                  **self._shared(InterpolatorConfig))
