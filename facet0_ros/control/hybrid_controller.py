"""Hybrid force–position controller: task-frame selection, Cartesian impedance and a force PI (pure core)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from facet0_sim.robot import (
    ARM_DOF,
    ARM_TORQUE_LIMITS,
    FT_SITE,
    HOME_POSTURE,
    ArmKinematics,
)
from facet0_sim.tasks.spec import SubGoal

Vector6 = tuple[float, float, float, float, float, float]
REAPPROACH_ACCELERATION = 0.5  # m/s², the rise of the re-approach speed limit once reapproach_time has passed
REAPPROACH_SPEED_FREE = 0.5  # m/s, past this the limit no longer binds (the interpolator's pace is 0.25 m/s)


def _check_range(name: str, value: float, low: float, high: float, low_open: bool = False) -> None:
    ok = np.isfinite(value) and (low < value if low_open else low <= value) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        raise ValueError(f"HybridControllerConfig.{name} = {value!r} out of range {bracket}{low}, {high}]")


def _check_vector(
    name: str, values: tuple[float, ...], size: int, low: float, high: float, low_open: bool = False
) -> None:
    if len(values) != size:
        raise ValueError(f"HybridControllerConfig.{name} must have {size} entries, got {values!r}")
    for v in values:
        _check_range(name, v, low, high, low_open)


@dataclass(frozen=True)
class HybridControllerConfig:
    """Gains and limits of the 200 Hz hybrid force–position law; task-frame vectors are [x y z rx ry rz].

    Args:
        period: s, the control period (integrator step, rate limits): 0.005 for 200 Hz.
        stiffness: K, impedance W = K e + D (v_d - v): N/m (translation), N·m/rad (rotation).
        damping_ratio: zeta, D_i = 2 zeta sqrt(K_i Lambda_ii), Lambda the task-frame Cartesian inertia
            (J M^-1 J^T)^-1 in kg, kg·m²; dimensionless.
        force_kp: dimensionless; force axes W = F_d + kp (F_d - F) + ki ∫(F_d - F) dt - D_f v, with F
            the measured wrench the tool applies to the environment.
        force_ki: 1/s, the integral gain of that law.
        force_integral_limit: N, N·m: anti-windup clamp on |ki ∫(F_d - F) dt| per axis.
        force_damping: D_f on force axes: N·s/m, N·m·s/rad (bounds the approach speed in free space to
            about (1 + kp) F_d / D_f before contact).
        contact_threshold: N, N·m; a force axis is in contact once the wrench the tool applies there
            along F_d reaches min(contact_threshold, |F_d| / 2). Only in contact does it integrate (no
            wind-up during a free-space approach) and drive with the full law.
        approach_speed: m/s; a translational force axis not yet in contact has its driving force capped
            at D_f (approach_speed - v), so the tool meets the surface at most this fast (the impact
            peak above F_d grows with it). D_f approach_speed must exceed contact_threshold.
        max_position_error: m, the position error fed to the impedance is clipped to this norm.
        max_orientation_error: rad, the orientation error fed to the impedance is clipped to this angle.
        max_wrench: N, N·m, the commanded task-frame wrench is clipped per axis to ± this.
        max_torque_step: N·m, the most the commanded torque of a joint may change per period: a torque rate
            of max_torque_step / period, so commands closer together than a period (a stalled loop working
            off its backlog) share one period's change, and one after a gap changes by one period's at most.
        torque_limits: (7,) N·m, the commanded torque is clipped to ± these.
        nullspace_stiffness: N·m/rad, tau_0 = k_ns (q_nominal - q) - d_ns dq, projected into the null space.
        nullspace_damping: N·m·s/rad, d_ns of that law.
        nominal_posture: (7,) rad, the posture the null space is pulled toward.
        engage_distance: m; a translational force axis starts every mode position-tracked (it
            follows the policy's target, so the policy sets the approach speed) and engages force
            regulation on contact: once the measured force along F_d reaches the contact threshold
            while the command is not behind the tool by more than this. It retracts to position
            tracking once the command lies more than this behind the tool. This is how a 7-D target
            approaches, presses and leaves a surface on a force-regulated axis.
        wrench_timeout: s, a wrench older than this is missing (force axes then hold position).
        reapproach_time: s; for this long after a missing wrench is back, a force axis that was not in contact
            approaches along F_d at most approach_speed until it engages (0: never); then the limit rises at
            REAPPROACH_ACCELERATION until it no longer binds (a sudden release would accelerate the tool
            hard enough for its inertia to read as contact on the F/T, and a falsely engaged axis crawls on).
        blend_time: s, the wrench is blended from the old to the new mode over this time at a switch.
    """

    period: float = 0.005
    stiffness: Vector6 = (2500.0, 2500.0, 2500.0, 120.0, 120.0, 120.0)
    damping_ratio: float = 1.0
    force_kp: float = 0.5
    force_ki: float = 10.0
    force_integral_limit: Vector6 = (20.0, 20.0, 20.0, 2.0, 2.0, 2.0)
    force_damping: Vector6 = (300.0, 300.0, 300.0, 4.0, 4.0, 4.0)
    contact_threshold: Vector6 = (2.0, 2.0, 2.0, 0.2, 0.2, 0.2)
    approach_speed: float = 0.01
    max_position_error: float = 0.01
    max_orientation_error: float = 0.1
    max_wrench: Vector6 = (80.0, 80.0, 80.0, 10.0, 10.0, 10.0)
    max_torque_step: float = 1.0
    torque_limits: tuple[float, ...] = tuple(float(t) for t in ARM_TORQUE_LIMITS)
    nullspace_stiffness: float = 10.0
    nullspace_damping: float = 3.0
    nominal_posture: tuple[float, ...] = tuple(float(q) for q in HOME_POSTURE)
    engage_distance: float = 0.002
    wrench_timeout: float = 0.05
    reapproach_time: float = 0.5
    blend_time: float = 0.1

    def __post_init__(self) -> None:
        _check_range("period", self.period, 0.0, 0.1, low_open=True)
        _check_vector("stiffness", self.stiffness, 6, 0.0, 20000.0)
        _check_range("damping_ratio", self.damping_ratio, 0.0, 5.0)
        _check_range("force_kp", self.force_kp, 0.0, 10.0)
        _check_range("force_ki", self.force_ki, 0.0, 200.0)
        _check_vector("force_integral_limit", self.force_integral_limit, 6, 0.0, 500.0)
        _check_vector("force_damping", self.force_damping, 6, 0.0, 5000.0)
        _check_vector("contact_threshold", self.contact_threshold, 6, 0.0, 100.0)
        _check_range("approach_speed", self.approach_speed, 0.0, 0.5, low_open=True)
        drive = np.asarray(self.force_damping[:3]) * self.approach_speed
        if np.any(drive <= np.asarray(self.contact_threshold[:3])):
            raise ValueError(f"HybridControllerConfig.approach_speed {self.approach_speed} m/s times force_damping "
                             f"{self.force_damping[:3]} = {drive} N must exceed contact_threshold "
                             f"{self.contact_threshold[:3]} N (else the tool never reaches contact force)")
        _check_range("max_position_error", self.max_position_error, 0.0, 0.5, low_open=True)
        _check_range("max_orientation_error", self.max_orientation_error, 0.0, np.pi, low_open=True)
        _check_vector("max_wrench", self.max_wrench, 6, 0.0, 1000.0, low_open=True)
        _check_range("max_torque_step", self.max_torque_step, 0.0, 100.0, low_open=True)
        _check_vector("torque_limits", self.torque_limits, ARM_DOF, 0.0, 1000.0, low_open=True)
        _check_range("nullspace_stiffness", self.nullspace_stiffness, 0.0, 500.0)
        _check_range("nullspace_damping", self.nullspace_damping, 0.0, 100.0)
        _check_vector("nominal_posture", self.nominal_posture, ARM_DOF, -2 * np.pi, 2 * np.pi)
        _check_range("engage_distance", self.engage_distance, 0.0, 0.1)
        _check_range("wrench_timeout", self.wrench_timeout, self.period, 1.0)
        _check_range("reapproach_time", self.reapproach_time, 0.0, 10.0)
        _check_range("blend_time", self.blend_time, 0.0, 5.0)


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, dtype=float)
    array.flags.writeable = False
    return array


@dataclass(frozen=True, eq=False)
class ControlMode:
    """What the controller regulates during one sub-goal.

    Args:
        selection: (6,) diagonal of S in the task frame, 1 = force-regulated, 0 = position-tracked.
        task_rotation: (3, 3) the task frame's orientation in the base frame.
        force_setpoint: (6,) N, N·m, task-frame wrench the tool applies to the environment (used on
            the selected axes).
        f_max: N, the commanded translational force is capped at this norm.
    """

    selection: np.ndarray = field(default_factory=lambda: np.zeros(6))
    task_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    force_setpoint: np.ndarray = field(default_factory=lambda: np.zeros(6))
    f_max: float = 70.0

    def __post_init__(self) -> None:
        for name, shape in (("selection", (6,)), ("task_rotation", (3, 3)), ("force_setpoint", (6,))):
            value = _frozen(getattr(self, name))
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"ControlMode.{name} must be finite with shape {shape}, got {value}")
            object.__setattr__(self, name, value)
        if np.any((self.selection < 0.0) | (self.selection > 1.0)):
            raise ValueError(f"ControlMode.selection {self.selection} must lie in [0, 1]")
        rotation = self.task_rotation
        if not np.allclose(rotation.T @ rotation, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0.0:
            raise ValueError(f"ControlMode.task_rotation {rotation.tolist()} is not a rotation matrix")
        if not (np.isfinite(self.f_max) and self.f_max > 0.0):
            raise ValueError(f"ControlMode.f_max {self.f_max} N must be > 0")

    @classmethod
    def from_subgoal(cls, subgoal: SubGoal, task_rotation: np.ndarray | None = None) -> ControlMode:
        """The mode of a sub-goal; task_rotation (3, 3) is the orientation of its task_frame in base."""
        return cls(selection=subgoal.selection, task_rotation=np.eye(3) if task_rotation is None else task_rotation,
                   force_setpoint=np.asarray(subgoal.force_setpoint), f_max=subgoal.f_max)

    def same_as(self, other: ControlMode) -> bool:
        return self is other or (self.f_max == other.f_max and np.array_equal(self.selection, other.selection)
                                 and np.array_equal(self.task_rotation, other.task_rotation)
                                 and np.array_equal(self.force_setpoint, other.force_setpoint))


@dataclass(frozen=True)
class ControllerOutput:
    """One cycle's command and status.

    Args:
        torque: (7,) N·m to command on top of the arm's own gravity compensation.
        wrench_command: (6,) [f N; tau N·m] the wrench commanded at the TCP, base axes (before J^T).
        pose_error: (6,) [m; rad] the bounded task-frame pose error fed to the impedance.
        force_error: (6,) N, N·m task-frame F_d - F on the force axes (0 elsewhere, NaN when missing).
        wrench_valid: the measured wrench was finite, fresh and flagged valid.
        target_held: the given target was not finite (or wrong length); the last valid one was used.
        blend: [0, 1] progress of the blend into the current mode (1 = settled).
        rate_limited: the per-cycle torque change limit was active on some joint.
    """

    torque: np.ndarray
    wrench_command: np.ndarray
    pose_error: np.ndarray
    force_error: np.ndarray
    wrench_valid: bool
    target_held: bool
    blend: float
    rate_limited: bool


@dataclass
class _ModeState:
    mode: ControlMode
    integral: np.ndarray  # (6,) ∫(F_d - F) dt, N·s, N·m·s, task frame
    engaged: np.ndarray  # (6,) bool: the force axis regulates force (else it tracks the target's position)
    # (3,) bool: a translational force axis whose wrench went missing before it engaged; until it engages (or its
    # command goes behind the tool) it approaches along F_d at most the re-approach speed (approach_speed for
    # reapproach_time after the wrench is back, then rising), whatever the target does
    reapproach: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))


@dataclass
class _CycleInputs:
    """What every mode's law reads in one cycle (base frame)."""

    position_error: np.ndarray  # (3,) m, bounded, to the target
    target_offset: np.ndarray  # (3,) m, unbounded target - tool position
    orientation_error: np.ndarray  # (3,) rad, bounded, to the target
    hold_error: np.ndarray | None  # (6,) [m; rad] bounded error to the hold pose, or None
    twist_error: np.ndarray  # (6,) v_d - v
    twist: np.ndarray  # (6,) v
    inertia: np.ndarray  # (6, 6) Cartesian inertia Lambda = (J M^-1 J^T)^-1
    mass_inv_jt: np.ndarray  # (7, 6) M^-1 J^T
    measured: np.ndarray | None  # (6,) environment-on-tool wrench about the TCP, or None when missing
    command_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) m, command - tool position
    reapproach_speed: float = np.inf  # m/s, the most a re-approaching force axis may move along F_d now


def _initial_engagement() -> np.ndarray:
    """Translational force axes start position-tracked; rotational ones always regulate."""
    return np.array([False, False, False, True, True, True])


def _clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


def _rotate6(rotation: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(6,) [a; b] with both halves rotated by rotation (3, 3)."""
    return (vector.reshape(2, 3) @ rotation.T).reshape(6)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for (3,) vectors (np.cross costs ~20x more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _task_diagonal(base_to_task: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """(6,) diagonal of T^T Lambda T, the base-frame Cartesian inertia (6, 6) seen in the task frame."""
    task_to_base = base_to_task.T
    linear = ((inertia[:3, :3] @ task_to_base) * task_to_base).sum(axis=0)
    angular = ((inertia[3:, 3:] @ task_to_base) * task_to_base).sum(axis=0)
    return np.maximum(np.concatenate([linear, angular]), 0.0)


class HybridController:
    """Hybrid force–position control at the TCP on a torque-controlled arm that compensates its own gravity.

    In the task frame, S selects the force-regulated axes and I - S the position-tracked ones:
    position axes get a Cartesian impedance on the bounded pose error, force axes a PI on the MEASURED
    contact wrench with feed-forward and damping; the wrench is bounded per axis and in translational
    norm (f_max), mapped with J^T, and joined by a null-space posture torque and the Coriolis term
    C(q, dq) dq. The payload's weight is not compensated (a held part sags m g / K on position axes;
    tare the F/T after grasping so the force loop does not count the part's weight as contact).
    The torque change is rate-limited (max_torque_step per period of elapsed time, one period at most), then
    clipped to the torque limits.

    Sign convention: ``ControlMode.force_setpoint`` is the wrench the tool applies to the environment;
    the measured wrench (FTProcessor) is the wrench the environment applies to the tool, so the
    applied wrench is its negative, and the force error is F_d + W_measured.

    Bad data: a NaN target keeps the last valid target (before any, the pose at the first step); a
    NaN, invalid or stale wrench is missing, and then the force axes hold the pose they had when it went
    missing (never driven as if the force were zero, nor toward a target past the surface) until a valid
    wrench returns; while held, a translational force axis pushes along F_d at most as hard as the tool
    pushed there in the last valid wrench, and never harder than f_max. Once the wrench is back, a force axis
    not in contact re-approaches along F_d at most ``approach_speed`` for ``reapproach_time`` or until it
    engages (a policy that went on planning while the arm held, e.g. a guarded move timed from its start,
    would otherwise send the tracked axis into the surface at the interpolator's speed). At a mode switch the
    new mode's integrator starts at zero and the commanded wrench blends from the old law to the new
    over ``blend_time``. reset() clears the target, the hold pose, the modes and the torque history.

    Args:
        config: gains and limits.
        kinematics: the arm model, updated by this controller once per step.
    """

    def __init__(self, config: HybridControllerConfig, kinematics: ArmKinematics) -> None:
        self.config = config
        self.kinematics = kinematics
        self._stiffness = np.asarray(config.stiffness, dtype=float)
        self._force_damping = np.asarray(config.force_damping, dtype=float)
        self._integral_limit = np.asarray(config.force_integral_limit, dtype=float)
        self._contact_threshold = np.asarray(config.contact_threshold, dtype=float)
        self._max_wrench = np.asarray(config.max_wrench, dtype=float)
        self._torque_limits = np.asarray(config.torque_limits, dtype=float)
        self._nominal = np.asarray(config.nominal_posture, dtype=float)
        self.reset()

    def reset(self) -> None:
        """Clear the reference: target, hold pose, modes, integrators and the torque history."""
        self._target: tuple[np.ndarray, np.ndarray] | None = None
        self._hold: tuple[np.ndarray, np.ndarray] | None = None
        self._last_measured: np.ndarray | None = None  # (6,) the last valid environment-on-tool wrench, base
        self._hold_measured: np.ndarray | None = None  # (6,) that wrench when the hold began
        self._wrench_back_s = -np.inf  # s, when a missing wrench last came back
        self._current: _ModeState | None = None
        self._previous: _ModeState | None = None
        self._switch_time = -np.inf
        self._last_torque = np.zeros(ARM_DOF)
        self._last_torque_time = -np.inf

    def step(self, q: np.ndarray, dq: np.ndarray, target_pose: np.ndarray, wrench: np.ndarray,
             wrench_stamp: float, mode: ControlMode, now: float, *, wrench_valid: bool = True,
             target_twist: np.ndarray | None = None, commanded_pose: np.ndarray | None = None) -> ControllerOutput:
        """One control cycle.

        Args:
            q: (7,) rad, joint positions.
            dq: (7,) rad/s, joint velocities.
            target_pose: (6,) [x y z m; rx ry rz rad rotation vector] TCP target in the base frame.
            wrench: (6,) [f N; tau N·m] the wrench the environment applies to the tool, in the F/T
                sensor frame about its origin (FTProcessor output).
            wrench_stamp: s, the time of that wrench on the clock of ``now``.
            mode: the sub-goal's control mode.
            now: s, the current time.
            wrench_valid: False marks the wrench missing regardless of its values.
            target_twist: (6,) [v m/s; w rad/s] base-frame velocity feed-forward of the target, or None.
            commanded_pose: (6,) the safe target the setpoint is interpolated toward (the policy's
                command), which decides whether a force axis engages; None: ``target_pose``.

        Returns:
            the torque command and the status of this cycle.
        """
        kin = self.kinematics
        kin.update(q, dq)
        position, rotation = kin.tcp_pose()
        target_held = self._accept_target(target_pose, position, rotation)
        measured = self._measured_wrench(wrench, wrench_stamp, now, wrench_valid, position)
        if measured is not None and self._hold is not None:
            self._wrench_back_s = now
        self._track_hold(measured, position, rotation)
        self._switch_mode(mode, now)
        inputs = self._cycle_inputs(position, rotation, dq, target_twist, measured)
        inputs.command_offset = self._command_offset(commanded_pose, position)
        inputs.reapproach_speed = self._reapproach_speed(now)
        command, pose_error, force_error = self._mode_wrench(self._current, inputs, integrate=True)
        blend = self._blend(now)
        if blend < 1.0:
            previous_command, _, _ = self._mode_wrench(self._previous, inputs, integrate=False)
            command = (1.0 - blend) * previous_command + blend * command
        torque, rate_limited = self._joint_torque(command, q, dq, inputs, now)
        return ControllerOutput(torque, command, pose_error, force_error, measured is not None,
                                target_held, blend, rate_limited)

    def _accept_target(self, target_pose: np.ndarray, position: np.ndarray, rotation: np.ndarray) -> bool:
        target = np.asarray(target_pose, dtype=float).reshape(-1)
        if target.shape == (6,) and np.all(np.isfinite(target)):
            self._target = (target[:3].copy(), pin.exp3(target[3:]))
            return False
        if self._target is None:
            self._target = (position.copy(), rotation.copy())
        return True

    def _measured_wrench(self, wrench: np.ndarray, stamp: float, now: float, valid: bool,
                         tcp_position: np.ndarray) -> np.ndarray | None:
        """(6,) environment-on-tool wrench about the TCP in base axes, or None when missing."""
        wrench = np.asarray(wrench, dtype=float).reshape(-1)
        fresh = np.isfinite(stamp) and 0.0 <= now - stamp <= self.config.wrench_timeout
        if not (valid and fresh and wrench.shape == (6,) and np.all(np.isfinite(wrench))):
            return None
        sensor_position, sensor_rotation = self.kinematics.frame_pose(FT_SITE)
        force = sensor_rotation @ wrench[:3]
        torque = sensor_rotation @ wrench[3:] + _cross(sensor_position - tcp_position, force)
        return np.concatenate([force, torque])

    def _track_hold(self, measured: np.ndarray | None, position: np.ndarray, rotation: np.ndarray) -> None:
        if measured is not None:
            self._hold = None
            self._last_measured = measured
        elif self._hold is None:
            self._hold = (position.copy(), rotation.copy())
            self._hold_measured = self._last_measured

    def _switch_mode(self, mode: ControlMode, now: float) -> None:
        if self._current is None:
            self._current = _ModeState(mode, np.zeros(6), _initial_engagement())
            return
        if self._current.mode.same_as(mode):
            return
        self._previous = self._current
        self._current = _ModeState(mode, np.zeros(6), _initial_engagement())
        self._switch_time = now

    def _blend(self, now: float) -> float:
        if self._previous is None or self.config.blend_time == 0.0:
            return 1.0
        s = min(max((now - self._switch_time) / self.config.blend_time, 0.0), 1.0)
        if s >= 1.0:
            self._previous = None
        return s * s * (3.0 - 2.0 * s)  # smoothstep: no wrench-rate step at either end

    def _command_offset(self, commanded_pose: np.ndarray | None, position: np.ndarray) -> np.ndarray:
        """(3,) m, commanded position - tool position in base (the target's when no command is given)."""
        if commanded_pose is not None:
            command = np.asarray(commanded_pose, dtype=float).reshape(-1)
            if command.shape == (6,) and np.all(np.isfinite(command)):
                return command[:3] - position
        return self._target[0] - position

    def _cycle_inputs(self, position: np.ndarray, rotation: np.ndarray, dq: np.ndarray,
                      target_twist: np.ndarray | None, measured: np.ndarray | None) -> _CycleInputs:
        kin, config = self.kinematics, self.config
        target_position, target_rotation = self._target
        position_error = _clip_norm(target_position - position, config.max_position_error)
        orientation_error = _clip_norm(pin.log3(target_rotation @ rotation.T), config.max_orientation_error)
        hold_error = None
        if self._hold is not None:
            hold_error = np.concatenate(
                [
                    _clip_norm(self._hold[0] - position, config.max_position_error),
                    _clip_norm(pin.log3(self._hold[1] @ rotation.T), config.max_orientation_error),
                ]
            )
        twist = np.array(kin.tcp_velocity())
        desired = np.zeros(6) if target_twist is None else np.asarray(target_twist, dtype=float)
        if desired.shape != (6,) or not np.all(np.isfinite(desired)):
            desired = np.zeros(6)
        jacobian = kin.tcp_jacobian()
        mass_inv_jt = np.linalg.solve(kin.mass_matrix(), jacobian.T)
        inertia = np.linalg.inv(jacobian @ mass_inv_jt)
        return _CycleInputs(
            position_error,
            target_position - position,
            orientation_error,
            hold_error,
            desired - twist,
            twist,
            inertia,
            mass_inv_jt,
            measured,
        )

    def _mode_wrench(self, state: _ModeState, inputs: _CycleInputs,
                     integrate: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Base-frame TCP wrench (6,) of one mode, and its task-frame pose error and force error."""
        config, mode = self.config, state.mode
        rt = mode.task_rotation.T  # base -> task
        pose_error = np.concatenate([rt @ inputs.position_error, rt @ inputs.orientation_error])
        if integrate:
            applied = None if inputs.measured is None else -_rotate6(rt, inputs.measured)
            if applied is None:
                state.reapproach |= (mode.selection[:3] > 0.0) & (mode.force_setpoint[:3] != 0.0)
            self._update_engagement(state, rt @ inputs.command_offset, applied)
        selection = mode.selection * state.engaged
        twist_error = _rotate6(rt, inputs.twist_error)
        if inputs.measured is None and inputs.hold_error is not None:
            # every force-selected axis, engaged or still approaching, holds while the wrench is missing:
            # without it a contact could not be felt. It holds at rest: damped toward zero velocity, not
            # toward the target's, which would drag the tool along the axis it must not move on.
            hold = _rotate6(rt, inputs.hold_error)
            pose_error = (1.0 - mode.selection) * pose_error + mode.selection * hold
            twist_error = (1.0 - mode.selection) * twist_error - mode.selection * _rotate6(rt, inputs.twist)
            selection = np.zeros(6)
        damping = 2.0 * config.damping_ratio * np.sqrt(self._stiffness * _task_diagonal(rt, inputs.inertia))
        impedance = self._stiffness * pose_error + damping * twist_error
        force_error = np.full(6, np.nan)
        wrench = impedance
        if inputs.measured is not None:
            applied = -_rotate6(rt, inputs.measured)  # the wrench the tool applies to the environment
            force_error = selection * (mode.force_setpoint - applied)
            task_twist = _rotate6(rt, inputs.twist)
            force = self._force_law(state, force_error, applied, task_twist, integrate)
            wrench = (1.0 - selection) * impedance + selection * force
            if np.isfinite(inputs.reapproach_speed):
                wrench[:3] = self._reapproach_cap(wrench[:3], state, applied[:3], task_twist[:3],
                                                  inputs.reapproach_speed)
        if inputs.measured is None and inputs.hold_error is not None:
            wrench[:3] = self._held_push(wrench[:3], mode, rt)
        wrench = np.clip(wrench, -self._max_wrench, self._max_wrench)
        wrench[:3] = _clip_norm(wrench[:3], mode.f_max)
        return _rotate6(mode.task_rotation, wrench), pose_error, force_error

    def _reapproach_speed(self, now: float) -> float:
        """m/s along F_d a re-approaching axis may move at ``now``: approach_speed for reapproach_time after the
        wrench came back, then rising at REAPPROACH_ACCELERATION; inf once that no longer binds."""
        config = self.config
        since = now - self._wrench_back_s - config.reapproach_time
        speed = config.approach_speed + REAPPROACH_ACCELERATION * max(since, 0.0)
        return speed if config.reapproach_time > 0.0 and speed < REAPPROACH_SPEED_FREE else np.inf

    def _reapproach_cap(self, force: np.ndarray, state: _ModeState, applied: np.ndarray,
                        velocity: np.ndarray, speed: float) -> np.ndarray:
        """(3,) N task-frame force with each re-approaching axis driving along F_d by at most D_f (speed - v)
        above the contact force it applies, as an engaged axis out of contact does at approach_speed."""
        along = np.sign(state.mode.force_setpoint[:3])
        capping = state.reapproach & ~state.engaged[:3] & (along != 0.0)
        headroom = np.maximum(applied * along, 0.0) + self._force_damping[:3] * (speed - velocity * along)
        return np.where(capping, along * np.minimum(force * along, headroom), force)

    def _held_push(self, force: np.ndarray, mode: ControlMode, rt: np.ndarray) -> np.ndarray:
        """(3,) N task-frame force with each held translational force axis pushing along F_d no harder than the
        tool pushed there in the last valid wrench (zero before any), and no harder than f_max; pulling back is
        not limited."""
        direction = np.sign(mode.force_setpoint[:3]) * (mode.selection[:3] > 0.0)
        applied = np.zeros(3) if self._hold_measured is None else -(rt @ self._hold_measured[:3])
        limit = np.minimum(np.maximum(applied * direction, 0.0), mode.f_max)
        capped = direction * np.minimum(force * direction, limit)
        return np.where(direction == 0.0, force, capped)

    def _update_engagement(self, state: _ModeState, task_offset: np.ndarray, applied: np.ndarray | None) -> None:
        """Engage a translational force axis on contact, retract it when the command goes behind the tool.

        Args:
            task_offset: (3,) m, command - tool position in the task frame.
            applied: (6,) the measured wrench the tool applies, task frame; None when missing.
        An axis regulated at 0 N has no direction to press in and always regulates."""
        setpoint = state.mode.force_setpoint[:3]
        direction = np.sign(setpoint)
        along = task_offset * direction  # > 0: command beyond the tool
        distance = self.config.engage_distance
        touching = np.zeros(3, dtype=bool) if applied is None else (
            applied[:3] * direction >= np.minimum(self._contact_threshold[:3], 0.5 * np.abs(setpoint)))
        engaged = state.engaged[:3]
        retracting = engaged & (along < -distance)
        engaging = ~engaged & touching & (direction != 0.0) & (along >= -distance)
        state.integral[:3][retracting] = 0.0
        state.engaged[:3] = (engaged & ~retracting) | engaging | (along == 0.0) & (state.mode.force_setpoint[:3] == 0.0)
        state.reapproach &= ~state.engaged[:3] & (along >= -distance)

    def _force_law(self, state: _ModeState, force_error: np.ndarray, applied: np.ndarray,
                   task_twist: np.ndarray, integrate: bool) -> np.ndarray:
        config, setpoint = self.config, state.mode.force_setpoint
        direction = np.sign(setpoint)
        engaged = applied * direction >= np.minimum(self._contact_threshold, 0.5 * np.abs(setpoint))
        if integrate and config.force_ki > 0.0:
            bound = self._integral_limit / config.force_ki
            state.integral = np.clip(state.integral + engaged * force_error * config.period, -bound, bound)
        wrench = (setpoint + config.force_kp * force_error + config.force_ki * state.integral
                  - self._force_damping * task_twist)
        # the drive along F_d exceeds the applied contact force by at most D_f (approach_speed - v)
        along = direction[:3]
        headroom = np.maximum(applied[:3] * along, 0.0) + self._force_damping[:3] * (
            config.approach_speed - task_twist[:3] * along)
        capped = along * np.minimum(wrench[:3] * along, headroom)
        wrench[:3] = np.where(along == 0.0, wrench[:3], capped)
        return wrench

    def _torque_step(self, now: float) -> float:
        """N·m per joint allowed since the last command: max_torque_step times the periods elapsed, at most one
        (a clock that went back, e.g. a sim reset, counts as a full period)."""
        elapsed = now - self._last_torque_time
        share = 1.0 if not elapsed >= 0.0 else min(1.0, elapsed / self.config.period * (1.0 + 1e-6))
        self._last_torque_time = now
        return self.config.max_torque_step * share

    def _joint_torque(self, command: np.ndarray, q: np.ndarray, dq: np.ndarray,
                      inputs: _CycleInputs, now: float) -> tuple[np.ndarray, bool]:
        kin, config = self.kinematics, self.config
        jacobian = kin.tcp_jacobian()
        posture = config.nullspace_stiffness * (self._nominal - q) - config.nullspace_damping * np.asarray(dq)
        # dynamically consistent null-space projector N^T = I - J^T Lambda J M^-1
        nullspace = posture - jacobian.T @ (inputs.inertia @ (inputs.mass_inv_jt.T @ posture))
        desired = jacobian.T @ command + nullspace + kin.coriolis_torque()
        step = self._torque_step(now)
        limited = np.clip(desired, self._last_torque - step, self._last_torque + step)
        torque = np.clip(limited, -self._torque_limits, self._torque_limits)
        self._last_torque = torque
        return torque.copy(), bool(np.any(limited != desired))
