"""Jerk-limited SE(3) setpoint interpolation (ruckig) between safety targets, stepped by the 200 Hz loop."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from ruckig import (
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

POSE_DIM = 6  # [x y z rx ry rz]
TARGET_DIM = 7  # [x y z rx ry rz gripper]


def canonical_rotation_vector(rotation: np.ndarray, reference: np.ndarray | None = None,
                              tolerance: float = 1e-6) -> np.ndarray:
    """The rotation vector (3,) of ``rotation`` (3, 3) with angle in [0, pi].

    At an angle within ``tolerance`` of pi, where r and -r are the same rotation, the sign that points
    into the hemisphere of ``reference`` (3,) is chosen (the previous target), else the one whose
    largest-magnitude component is positive, so the same rotation always maps to the same vector.
    """
    rotvec = pin.log3(rotation)
    if np.pi - np.linalg.norm(rotvec) > tolerance:
        return rotvec
    if reference is not None and np.linalg.norm(reference) > 0.0:
        return rotvec if float(rotvec @ reference) >= 0.0 else -rotvec
    return rotvec if rotvec[np.argmax(np.abs(rotvec))] >= 0.0 else -rotvec


def _check_positive(owner: str, name: str, value: float, upper: float) -> None:
    if not (np.isfinite(value) and 0.0 < value <= upper):
        raise ValueError(f"{owner}.{name} = {value!r} out of range (0, {upper}]")


@dataclass(frozen=True)
class InterpolatorConfig:
    """Limits of the jerk-limited setpoint stream; each is per axis (ruckig limits every DoF alone).

    Args:
        enabled: False makes the interpolator a pass-through (the setpoint jumps to each target).
        period: s, the control period the interpolator is stepped at (0.005 for 200 Hz).
        max_linear_velocity: m/s, per base axis.
        max_linear_acceleration: m/s².
        max_linear_jerk: m/s³.
        max_angular_velocity: rad/s, per component of the rotation vector of the relative rotation.
        max_angular_acceleration: rad/s².
        max_angular_jerk: rad/s³.
    """

    enabled: bool = True
    period: float = 0.005
    max_linear_velocity: float = 0.25
    max_linear_acceleration: float = 2.0
    max_linear_jerk: float = 40.0
    max_angular_velocity: float = 1.0
    max_angular_acceleration: float = 8.0
    max_angular_jerk: float = 160.0

    def __post_init__(self) -> None:
        _check_positive("InterpolatorConfig", "period", self.period, 0.1)
        for name, upper in (("max_linear_velocity", 2.0), ("max_linear_acceleration", 50.0),
                            ("max_linear_jerk", 5000.0), ("max_angular_velocity", 10.0),
                            ("max_angular_acceleration", 200.0), ("max_angular_jerk", 50000.0)):
            _check_positive("InterpolatorConfig", name, getattr(self, name), upper)


class SetpointInterpolator:
    """Follows the latest safe target with a jerk-limited trajectory, one control period per step().

    Translation is interpolated in base coordinates; rotation as the rotation vector of the rotation
    relative to an anchor orientation that is re-set to the current setpoint whenever a new target
    arrives, so the interpolated rotation vector stays small and the path is the shortest rotation.
    Velocity and acceleration carry over a re-anchoring through the right Jacobian of exp (Pinocchio
    ``Jexp3``), so a target change mid-motion does not make the setpoint jerk.

    Args:
        config: the limits and the period.
    """

    def __init__(self, config: InterpolatorConfig) -> None:
        self.config = config
        self._ruckig = Ruckig(POSE_DIM, config.period)
        self._input = InputParameter(POSE_DIM)
        self._output = OutputParameter(POSE_DIM)
        self._input.max_velocity = [config.max_linear_velocity] * 3 + [config.max_angular_velocity] * 3
        self._input.max_acceleration = [config.max_linear_acceleration] * 3 + [config.max_angular_acceleration] * 3
        self._input.max_jerk = [config.max_linear_jerk] * 3 + [config.max_angular_jerk] * 3
        self._input.synchronization = Synchronization.Phase
        self._anchor = np.eye(3)  # orientation the interpolated rotation vector is relative to
        self._setpoint = np.full(TARGET_DIM, np.nan)
        self._twist = np.zeros(POSE_DIM)
        self._target: np.ndarray | None = None
        self._finished = True

    @property
    def active(self) -> bool:
        """True once reset() gave the interpolator a start pose."""
        return bool(np.all(np.isfinite(self._setpoint)))

    @property
    def finished(self) -> bool:
        """True when the setpoint has reached the latest target at rest."""
        return self._finished

    @property
    def target(self) -> np.ndarray:
        """(7,) the safe target the setpoint is heading to."""
        return self._target.copy()

    @property
    def twist(self) -> np.ndarray:
        """(6,) [v m/s; w rad/s] of the setpoint in base axes (the velocity feed-forward)."""
        return self._twist.copy()

    def reset(self, pose: np.ndarray) -> None:
        """Start at rest at ``pose``: (7,) [x y z rx ry rz gripper], e.g. the measured TCP state.

        Args:
            pose: (7,) m, rad, opening fraction; must be finite.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (TARGET_DIM,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"SetpointInterpolator.reset pose must be 7 finite numbers, got {pose}")
        self._anchor = pin.exp3(pose[3:6])
        self._setpoint = pose.copy()
        self._twist = np.zeros(POSE_DIM)
        self._target = pose.copy()
        self._input.current_position = [*pose[:3], 0.0, 0.0, 0.0]
        self._input.current_velocity = [0.0] * POSE_DIM
        self._input.current_acceleration = [0.0] * POSE_DIM
        self._set_ruckig_target(pose)
        self._finished = True

    def set_target(self, target: np.ndarray) -> None:
        """Re-plan toward a new safe target (7,) from the current setpoint, velocity and acceleration.

        Args:
            target: (7,) [x y z rx ry rz gripper], the safety operator's output (finite by construction).
        """
        if not self.active:
            raise RuntimeError("SetpointInterpolator.set_target before reset(pose)")
        target = np.asarray(target, dtype=float)
        if target.shape != (TARGET_DIM,) or not np.all(np.isfinite(target)):
            raise ValueError(f"SetpointInterpolator target must be 7 finite numbers, got {target}")
        self._target = target.copy()
        self._reanchor()
        self._set_ruckig_target(target)
        self._finished = False

    def step(self) -> np.ndarray:
        """Advance one period; returns the (7,) setpoint [x y z rx ry rz gripper] for the controller."""
        if not self.active:
            raise RuntimeError("SetpointInterpolator.step before reset(pose)")
        if not self.config.enabled:
            self._setpoint = self._target.copy()
            self._twist[:] = 0.0
            self._finished = True
            return self._setpoint.copy()
        if not self._finished:
            try:
                result = self._ruckig.update(self._input, self._output)
            except RuckigError:
                result = self._replan_nudged()
            if result not in (Result.Working, Result.Finished):
                raise RuntimeError(f"ruckig failed with {result} for target {self._target}")
            self._output.pass_to_input(self._input)
            self._finished = result == Result.Finished
        self._write_setpoint()
        return self._setpoint.copy()

    def _replan_nudged(self) -> Result:
        """Retry a plan ruckig failed on, with the target moved by a nanometre per try.

        ruckig 0.19 raises on some exact distances at a boundary between its profile types (e.g.
        0.01 m + 1 ulp at 2 m/s², 40 m/s³); a target 1e-9 away plans normally.
        """
        target = list(self._input.target_position)
        for attempt in range(1, 4):
            self._input.target_position = [t + attempt * 1e-9 for t in target]
            try:
                return self._ruckig.update(self._input, self._output)
            except RuckigError:
                continue
        raise RuntimeError(f"ruckig failed to plan toward target {self._target}")

    def _set_ruckig_target(self, target: np.ndarray) -> None:
        relative = pin.log3(self._anchor.T @ pin.exp3(target[3:6]))
        self._input.target_position = [*target[:3], *relative]
        self._input.target_velocity = [0.0] * POSE_DIM
        self._input.target_acceleration = [0.0] * POSE_DIM
        self._setpoint[6] = target[6]  # the gripper is passed through, not interpolated

    def _reanchor(self) -> None:
        """Move the anchor to the current setpoint orientation, carrying velocity and acceleration."""
        rotvec = np.asarray(self._input.current_position[3:])
        jexp = pin.Jexp3(rotvec)
        body_velocity = jexp @ np.asarray(self._input.current_velocity[3:])
        body_acceleration = jexp @ np.asarray(self._input.current_acceleration[3:])
        self._anchor = self._anchor @ pin.exp3(rotvec)
        self._input.current_position = [*self._input.current_position[:3], 0.0, 0.0, 0.0]
        self._input.current_velocity = [*self._input.current_velocity[:3], *body_velocity]
        self._input.current_acceleration = [*self._input.current_acceleration[:3], *body_acceleration]

    def _write_setpoint(self) -> None:
        position = np.asarray(self._input.current_position)
        velocity = np.asarray(self._input.current_velocity)
        rotation = self._anchor @ pin.exp3(position[3:])
        self._setpoint[:3] = position[:3]
        self._setpoint[3:6] = canonical_rotation_vector(rotation, self._target[3:6])
        self._twist[:3] = velocity[:3]
        self._twist[3:] = rotation @ (pin.Jexp3(position[3:]) @ velocity[3:])


def tcp_state(position: np.ndarray, rotation: np.ndarray, opening: float) -> np.ndarray:
    """(7,) [x y z rx ry rz gripper] of a measured TCP pose and gripper opening."""
    return np.concatenate([position, pin.log3(rotation), [opening]])
