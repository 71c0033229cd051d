"""In-process device backends: the arm, gripper, F/T sensor and cameras of a Cell, as direct objects."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from facet0_sim.devices.faults import FaultInjector
from facet0_sim.devices.interfaces import (
    ARM_DOF,
    ArmDevice,
    ArmState,
    CameraDevice,
    FrameSet,
    FTSensorDevice,
    GripperDevice,
    GripperState,
    WrenchSample,
)

if TYPE_CHECKING:
    from facet0_sim.cell import Cell


def checked_torque(torque: Any) -> np.ndarray:
    """A torque command as (7,) float64 N·m; raises ValueError on a wrong shape or a non-finite entry.

    A real arm refuses such a command (libfranka raises); the device does the same rather than
    guess, and the driver keeps its last safe command.
    """
    array = np.asarray(torque, dtype=np.float64)
    if array.shape != (ARM_DOF,):
        raise ValueError(f"torque: shape {array.shape}, expected ({ARM_DOF},) N·m")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"torque: {array} has non-finite entries")
    return array


def checked_opening(opening: float) -> float:
    """A gripper opening as a float in [0 closed, 1 open]; raises ValueError outside it or on NaN."""
    value = float(opening)
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise ValueError(f"opening: {opening}, allowed [0 closed, 1 open]")
    return value


class InProcessArm:
    """The cell's 7-DoF arm; effort is the torque applied on top of its gravity compensation.

    Args:
        cell: the simulated cell; read_state() samples it at ``cell.time``.
    """

    def __init__(self, cell: Cell) -> None:
        self._cell = cell

    def read_state(self) -> ArmState:
        cell = self._cell
        return ArmState(
            stamp=cell.time,
            position=np.array(cell.arm_joint_positions(), dtype=np.float64),
            velocity=np.array(cell.arm_joint_velocities(), dtype=np.float64),
            effort=np.array(cell.arm_applied_torque(), dtype=np.float64),
        )

    def write_torque(self, torque: np.ndarray) -> None:
        """Command (7,) N·m on top of gravity compensation (the cell clips to the torque limits)."""
        self._cell.set_arm_torque(checked_torque(torque))


class InProcessGripper:
    """The cell's parallel gripper.

    Args:
        cell: the simulated cell.
    """

    def __init__(self, cell: Cell) -> None:
        self._cell = cell

    def read_state(self) -> GripperState:
        cell = self._cell
        return GripperState(
            stamp=cell.time,
            width=float(cell.gripper_width()),
            opening=float(cell.gripper_opening()),
            grasping=bool(cell.is_grasping()),
        )

    def command(self, opening: float) -> None:
        """Command the opening as a fraction [0 closed, 1 open]."""
        self._cell.set_gripper_opening(checked_opening(opening))


class InProcessFTSensor:
    """The cell's wrist F/T sensor, read through its sensor model (bias, noise, saturation).

    Args:
        cell: the simulated cell.
        faults: the cell's fault injector (``facet0_sim.devices.faults``); None injects nothing.
    """

    def __init__(self, cell: Cell, faults: FaultInjector | None = None) -> None:
        self._cell = cell
        self._faults = faults

    def read(self) -> WrenchSample:
        sample = self._cell.ft_sample()
        return sample if self._faults is None else self._faults.ft(sample)


class InProcessCameras:
    """The cell's three RGB cameras, rendered on each read (not while a stall holds the last frame set).

    Args:
        cell: the simulated cell.
        faults: the cell's fault injector (``facet0_sim.devices.faults``); None injects nothing.
    """

    def __init__(self, cell: Cell, faults: FaultInjector | None = None) -> None:
        self._cell = cell
        self._faults = faults

    def view_names(self) -> tuple[str, ...]:
        return tuple(self._cell.camera_names())

    def read_frames(self) -> FrameSet:
        if self._faults is None:
            return self._cell.render_frames()
        held = self._faults.held_frames(self._cell.time)
        return held if held is not None else self._faults.frames(self._cell.render_frames())


@dataclass(frozen=True)
class DeviceSet:
    """The four devices of one cell, whichever transport they come through.

    Args:
        arm, gripper, ft_sensor, cameras: the devices.
    """

    arm: ArmDevice
    gripper: GripperDevice
    ft_sensor: FTSensorDevice
    cameras: CameraDevice

    def close(self) -> None:
        """Detach every device that holds a connection (those with a ``close()``); idempotent."""
        for device in (self.arm, self.gripper, self.ft_sensor, self.cameras):
            close = getattr(device, "close", None)
            if close is not None:
                close()

    def __enter__(self) -> DeviceSet:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def in_process_devices(cell: Cell, faults: FaultInjector | None = None) -> DeviceSet:
    """The four in-process devices of ``cell``, the F/T sensor and cameras through ``faults`` if given."""
    return DeviceSet(
        arm=InProcessArm(cell),
        gripper=InProcessGripper(cell),
        ft_sensor=InProcessFTSensor(cell, faults),
        cameras=InProcessCameras(cell, faults),
    )
