"""The sim's side: ShmCellServer serves a Cell's devices over one segment, stepped by the sim process."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from facet0_sim.devices.faults import FaultInjector
from facet0_sim.devices.inprocess import in_process_devices
from facet0_sim.devices.interfaces import FrameSet
from facet0_sim.devices.layout import CellLayout
from facet0_sim.devices.shm.segment import CellSegment
from facet0_sim.devices.shm.signals import SampleNotifier

if TYPE_CHECKING:
    from facet0_sim.cell import Cell


def _sample_values(sample: Any) -> dict[str, Any]:
    """A state dataclass as record values: record fields are named after the sample's fields."""
    return {field.name: getattr(sample, field.name) for field in dataclasses.fields(sample)}


@dataclass(frozen=True)
class ShmServerConfig:
    """How the server publishes frames and guards the torque command.

    Args:
        frame_period: device time between published frame sets, s (1/15: the 15 Hz cameras);
            rendering every control period would cost more than the period itself.
        torque_timeout: device time without a fresh torque command after which the server commands
            zero torque (the arm then only holds itself against gravity), s; None holds the last
            command forever, as the ArmDevice protocol states.
    """

    frame_period: float = 1.0 / 15.0
    torque_timeout: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.frame_period) and 0.0 < self.frame_period <= 10.0):
            raise ValueError(f"frame_period: {self.frame_period} s, allowed (0, 10]")
        if self.torque_timeout is not None and not (
            math.isfinite(self.torque_timeout) and 0.0 < self.torque_timeout <= 10.0
        ):
            raise ValueError(f"torque_timeout: {self.torque_timeout} s, allowed (0, 10] or None")


@dataclass(frozen=True)
class ServerHealth:
    """Counters of a server, for the sim node's diagnostics.

    Args:
        publishes: state publications (one per control period).
        frames_published: frame sets published.
        arm_commands / gripper_commands: fresh commands applied.
        rejected_commands: commands refused as malformed (non-finite, out of range); the last good one holds.
        torque_timeouts: times the torque watchdog zeroed a stale command.
        arm_command_age: device time since the last fresh torque command, s (inf before the first).
    """

    publishes: int
    frames_published: int
    arm_commands: int
    gripper_commands: int
    rejected_commands: int
    torque_timeouts: int
    arm_command_age: float


class ShmCellServer:
    """Serves a Cell's devices over a shared-memory segment; the sim process owns and steps it.

    Per control period ``step()`` applies the latest commands, advances the cell one control period
    and publishes the device states (frames every ``frame_period``). The constructor publishes a
    first full set before clients can attach, so a client never sees an empty record. The server
    owns the ``CellSegment``: ``close()``, the context manager (also on an exception) or interpreter
    exit unlink it; nothing is left in /dev/shm after any of them.

    Args:
        cell: the simulated cell.
        name: segment name clients attach by; None -> ``new_session_name()``.
        config: frame rate and torque watchdog.
        faults: the cell's fault injector: the F/T samples and frame sets are published through it,
            and one the injector holds (a stopped stream, a stalled camera) is not published again,
            so clients see no new sample and a growing ``staleness()``. None injects nothing.
    """

    def __init__(self, cell: Cell, name: str | None = None, config: ShmServerConfig = ShmServerConfig(),
                 faults: FaultInjector | None = None) -> None:
        self._cell = cell
        self._devices = in_process_devices(cell, faults)
        self._config = config
        frames = self._devices.cameras.read_frames()
        views = tuple(self._devices.cameras.view_names())
        height, width, _ = frames.images[views[0]].shape
        self._layout = CellLayout(view_names=views, height=int(height), width=int(width))
        self._segment = CellSegment(self._layout, name)
        self._notifier = SampleNotifier(self._segment.name)
        self._records = self._segment.records
        self._counts = dict.fromkeys(("publishes", "frames", "arm", "gripper", "rejected", "timeouts"), 0)
        self._arm_seq = self._gripper_seq = 0
        self._last_torque_time: float | None = None
        self._torque_zeroed = False
        self._next_frame_time = cell.time
        self._ft_stamp = self._frames_stamp = None  # stamps last published (a held sample is not republished)
        try:
            self._publish_states()
            self.publish_frames(frames)
            self._segment.open()
        except BaseException:
            self.close()
            raise

    @property
    def name(self) -> str:
        """The segment name to give clients."""
        return self._segment.name

    @property
    def layout(self) -> CellLayout:
        return self._layout

    @property
    def closed(self) -> bool:
        return self._segment.closed

    def step(self) -> None:
        """One control period: apply the latest commands, advance ``cell.substeps`` physics steps, publish."""
        self.apply_commands()
        self._cell.step(self._cell.substeps)
        self.publish()

    def apply_commands(self) -> None:
        """Apply each command record written since the last call; run the torque watchdog."""
        self._check_open()
        arm = self._records["arm_command"].try_read()
        if arm is not None and arm[1] != self._arm_seq:
            self._arm_seq = arm[1]
            if self._apply(self._devices.arm.write_torque, arm[0]["torque"], "arm"):
                self._last_torque_time, self._torque_zeroed = self._cell.time, False
        gripper = self._records["gripper_command"].try_read()
        if gripper is not None and gripper[1] != self._gripper_seq:
            self._gripper_seq = gripper[1]
            self._apply(self._devices.gripper.command, float(gripper[0]["opening"]), "gripper")
        self._watch_torque()

    def _apply(self, command: Any, value: Any, count: str) -> bool:
        try:
            command(value)
        except ValueError:  # a malformed command from a foreign writer: keep the last good one
            self._counts["rejected"] += 1
            return False
        self._counts[count] += 1
        return True

    def _watch_torque(self) -> None:
        timeout = self._config.torque_timeout
        if timeout is None or self._last_torque_time is None or self._torque_zeroed:
            return
        if self._cell.time - self._last_torque_time > timeout:
            self._devices.arm.write_torque(np.zeros(7))
            self._torque_zeroed = True
            self._counts["timeouts"] += 1

    def publish(self) -> None:
        """Publish the arm, gripper and F/T states; and a frame set when one is due."""
        self._check_open()
        self._publish_states()
        if self._cell.time >= self._next_frame_time - 1e-9:
            self.publish_frames()

    def reset(self, seed: int) -> None:
        """Reset the cell (``cell.reset(seed)``) and publish its new states and frames at once.

        Device time restarts with the cell; the frame schedule and the torque watchdog's clock restart with it.
        """
        self._check_open()
        self._cell.reset(seed)
        self._next_frame_time = self._cell.time
        if self._last_torque_time is not None:  # the watchdog keeps guarding a command the cell still holds
            self._last_torque_time = self._cell.time
        self._ft_stamp = self._frames_stamp = None  # the new trial's first samples are always published
        self._publish_states()
        self.publish_frames()

    def _publish_states(self) -> None:
        devices = self._devices
        self._records["arm_state"].write(_sample_values(devices.arm.read_state()))
        self._records["gripper_state"].write(_sample_values(devices.gripper.read_state()))
        ft = devices.ft_sensor.read()
        self._counts["publishes"] += 1
        self._notifier.notify("arm")
        if ft.stamp != self._ft_stamp:  # a stopped stream (fault injection) publishes nothing new
            self._records["ft_sample"].write(_sample_values(ft))
            self._ft_stamp = ft.stamp
            self._notifier.notify("ft")

    def publish_frames(self, frames: FrameSet | None = None) -> None:
        """Render (or take ``frames``) and publish a frame set now.

        Frames fall due on a fixed grid of ``frame_period`` (at the first control period at or past
        each grid point), so the average rate is exactly 1 / frame_period even when the period is
        not a whole number of control periods; an extra call does not shift the grid.
        """
        self._check_open()
        frames = self._devices.cameras.read_frames() if frames is None else frames
        while self._next_frame_time <= self._cell.time + 1e-9:
            self._next_frame_time += self._config.frame_period
        if frames.stamp == self._frames_stamp:  # a stalled camera (fault injection): nothing new
            return
        images = np.stack([frames.images[view] for view in self._layout.view_names])
        self._records["frames"].write({"stamp": frames.stamp, "images": images})
        self._frames_stamp = frames.stamp
        self._counts["frames"] += 1
        self._notifier.notify("frames")

    def health(self) -> ServerHealth:
        counts = self._counts
        last = self._last_torque_time
        return ServerHealth(
            publishes=counts["publishes"],
            frames_published=counts["frames"],
            arm_commands=counts["arm"],
            gripper_commands=counts["gripper"],
            rejected_commands=counts["rejected"],
            torque_timeouts=counts["timeouts"],
            arm_command_age=math.inf if last is None else self._cell.time - last,
        )

    def close(self) -> None:
        """Mark the segment closed, unmap and unlink it; idempotent."""
        self._notifier.close()
        self._segment.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f"ShmCellServer {self.name!r} is closed")
