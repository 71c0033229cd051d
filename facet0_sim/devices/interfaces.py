"""Device interfaces: what a driver node sees of the arm, gripper, F/T sensor and cameras.

A backend (the MuJoCo cell in-process, the cell over shared memory, or a real robot) implements
these protocols; driver nodes depend on nothing else. All times are seconds on the device clock
(sim time for the MuJoCo backends). Frames: joint space for the arm; the F/T sensor frame
(site ``ft_site``, z along the flange axis, pointing out of the flange) for wrenches.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

ARM_DOF = 7


@dataclass(frozen=True)
class ArmState:
    """One sample of the arm's joint encoders and torque sensors.

    Args:
        stamp: device time, s.
        position: (7,) rad.
        velocity: (7,) rad/s.
        effort: (7,) N·m, the torque last applied (excluding the device's own gravity compensation).
    """

    stamp: float
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


@dataclass(frozen=True)
class GripperState:
    """One sample of the parallel gripper.

    Args:
        stamp: device time, s.
        width: finger opening, m (0 closed).
        opening: the same as a fraction of the maximum opening, [0, 1].
        grasping: True while an object is held between the fingers.
    """

    stamp: float
    width: float
    opening: float
    grasping: bool


@dataclass(frozen=True)
class WrenchSample:
    """One raw F/T reading in the sensor frame, with the sensor's bias, noise and saturation.

    Args:
        stamp: device time, s.
        force: (3,) N.
        torque: (3,) N·m.
        saturated: True if any channel hit its range.
    """

    stamp: float
    force: np.ndarray
    torque: np.ndarray
    saturated: bool


@dataclass(frozen=True)
class FrameSet:
    """Three RGB views rendered at one instant.

    Args:
        stamp: device time, s.
        images: view name -> (H, W, 3) uint8.
    """

    stamp: float
    images: Mapping[str, np.ndarray]


@runtime_checkable
class ArmDevice(Protocol):
    """A torque-controlled 7-DoF arm that compensates its own gravity, as a Panda does."""

    def read_state(self) -> ArmState: ...

    def write_torque(self, torque: np.ndarray) -> None:
        """Command (7,) N·m on top of the device's gravity compensation; held until the next write."""


@runtime_checkable
class GripperDevice(Protocol):
    def read_state(self) -> GripperState: ...

    def command(self, opening: float) -> None:
        """Command the opening as a fraction [0 closed, 1 open]; held until the next command."""


@runtime_checkable
class FTSensorDevice(Protocol):
    def read(self) -> WrenchSample: ...


@runtime_checkable
class CameraDevice(Protocol):
    def view_names(self) -> tuple[str, ...]: ...

    def read_frames(self) -> FrameSet: ...
